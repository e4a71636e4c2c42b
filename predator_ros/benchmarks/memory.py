"""Memory on a long run: RSS while a 10 000-keyframe synthetic stream runs through the pipeline.

    nice -n 10 predator-ros benchmark memory --keyframes 10000 \
        --write-markdown docs/BENCHMARKS.md

The clouds are the first `--scans` scans of a generated sequence, voxelised, cycled with fresh noise
(so every keyframe holds its own arrays), driven along a straight line (one keyframe each 1.6 m). Every keyframe
is encoded as if it were verified: the encoding is a buffer of the size of a real PREDATOR encoding
of the first cloud (running the network 10 000 times would take hours; its size is what matters
here). Caps: the keyframe.max_count / max_clouds / max_encodings given, place-recognition
descriptors capped at max_clouds. Reports RSS, keyframes, clouds, encodings and descriptors held.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, write_json
from predator_ros.data.kitti import KittiSequence
from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.tool import given_argv, tool

KEYFRAME = MappingConfig().keyframe


def rss_mib() -> float:
    line = next(line for line in Path("/proc/self/status").read_text().splitlines() if line.startswith("VmRSS"))
    return int(line.split()[1]) / 1024


def encoding_bytes(cloud: np.ndarray) -> int:
    """Bytes of the tensors in a real (compacted) PREDATOR encoding of `cloud`."""
    import torch

    from predator_ros.registration import PredatorRegistration

    encoded = PredatorRegistration().encode(cloud)
    return sum(
        value.nbytes if isinstance(value, torch.Tensor) else sum(t.nbytes for t in value)
        for value in (
            encoded.points,
            encoded.upsamples,
            encoded.superpoint_knn,
            encoded.skips,
            encoded.superpoint_features,
        )
    )


def after_caps(samples: list[dict], max_count: int) -> str:
    """One line: how RSS moved once every cap binds."""
    bound = [s for s in samples if s["keyframes_seen"] >= max_count]
    if len(bound) < 2:
        return "The stream ended before every cap bound.\n"
    return (
        f"Once every cap binds ({bound[0]['keyframes_seen']} keyframes on), RSS moves by "
        f"{bound[-1]['rss_mib'] - bound[0]['rss_mib']:+.0f} MiB over the next "
        f"{bound[-1]['keyframes_seen'] - bound[0]['keyframes_seen']} keyframes.\n"
    )


def command(
    data_root: Annotated[Path, typer.Option()] = Path("runs/data/synthetic_kitti"),
    sequence: Annotated[str, typer.Option()] = "07",
    scans: Annotated[int, typer.Option(help="distinct scans, cycled")] = 20,
    keyframes: Annotated[int, typer.Option()] = 10_000,
    max_count: Annotated[int, typer.Option()] = KEYFRAME.max_count,
    max_clouds: Annotated[int, typer.Option()] = KEYFRAME.max_clouds,
    max_encodings: Annotated[int, typer.Option()] = KEYFRAME.max_encodings,
    place_recognition: Annotated[Literal["none", "scan_context"], typer.Option()] = "scan_context",
    every: Annotated[int, typer.Option(help="sample RSS every N keyframes")] = 500,
    out: Annotated[Path | None, typer.Option()] = None,
    write_markdown: Annotated[Path | None, typer.Option(help="replace '## Memory' here")] = None,
) -> int:
    report = Report("benchmark memory", given_argv(), prefix="nice -n 10 ")
    drive = KittiSequence(data_root, sequence)
    voxel = MappingConfig().keyframe.voxel_size  # voxelised once here so the stream spends its time in the pipeline
    clouds = [voxel_downsample(drive.scan(i)[:, :3].astype(float), voxel) for i in range(scans)]
    size = encoding_bytes(clouds[0])
    config = with_updates(
        MappingConfig(),
        {
            "keyframe.max_count": max_count,
            "keyframe.max_clouds": max_clouds,
            "keyframe.max_encodings": max_encodings,
            "loop.place_recognition": place_recognition,
            "pose_graph.enabled": False,
        },
    )  # the graph keeps every pose by design; these caps are about clouds
    pipeline = LoopClosurePipeline(
        config, lambda source, target, init: None, lambda keyframe: np.ones(size, dtype=np.uint8)
    )
    rng, samples = np.random.default_rng(0), []
    start = rss_mib()
    for i in range(keyframes):
        points = clouds[i % len(clouds)] + rng.normal(0, 0.02, clouds[i % len(clouds)].shape)
        events = pipeline.process_scan(i * 0.16, points, from_xyz_rpy(1.6 * i, 0, 0, 0, 0, 0))
        for keyframe in events.keyframes:  # as the verifier does: encode a snapshot, cached if still stored
            pipeline.encode_keyframe(dataclasses.replace(keyframe))
        if (i + 1) % every == 0:
            stored = pipeline.keyframes.stored()
            sample = {
                "keyframes_seen": i + 1,
                "rss_mib": round(rss_mib(), 1),
                "keyframes": len(stored),
                "clouds": int(pipeline.keyframes.has_cloud().sum()),
                "encodings": sum(k.encoding is not None for k in stored),
                "descriptors": len(pipeline.places.index) if pipeline.places is not None else 0,
            }
            samples.append(sample)
            print(json.dumps(sample), flush=True)
    result = {
        "start_rss_mib": round(start, 1),
        "encoding_mib": round(size / 2**20, 2),
        "samples": samples,
        "caps": {"max_count": max_count, "max_clouds": max_clouds, "max_encodings": max_encodings},
    }
    write_json(out, result)
    if write_markdown:
        rows = [
            f"| {s['keyframes_seen']} | {s['rss_mib']:.0f} | {s['keyframes']} | {s['clouds']} | "
            f"{s['encodings']} | {s['descriptors']} |"
            for s in samples
        ]
        body = "\n".join(
            [
                f"RSS before the stream {start:.0f} MiB "
                f"(Python, torch and the model loaded once to size the encoding: {size / 2**20:.1f} MiB each). "
                f"Caps: max_count {max_count}, max_clouds {max_clouds}, max_encodings {max_encodings}; "
                f"place recognition {place_recognition}.\n",
                after_caps(samples, max_count),
                "| keyframes seen | RSS (MiB) | keyframes held | clouds | encodings | descriptors |",
                "| --- | --- | --- | --- | --- | --- |",
                *rows,
            ]
        )
        report.write(write_markdown, "## Memory", report.section(body), "memory", result)
    return 0


main = tool(command)
