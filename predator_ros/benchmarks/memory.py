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

import argparse
import dataclasses
import json
import os
import platform
import shlex
import sys
from pathlib import Path

import numpy as np

from predator_ros.benchmarks.results import store, write_section
from predator_ros.data.kitti import KittiSequence
from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data-root", type=Path, default=Path("runs/data/synthetic_kitti"))
    parser.add_argument("--sequence", default="07")
    parser.add_argument("--scans", type=int, default=20, help="distinct scans, cycled")
    parser.add_argument("--keyframes", type=int, default=10_000)
    parser.add_argument("--max-count", type=int, default=MappingConfig().keyframe.max_count)
    parser.add_argument("--max-clouds", type=int, default=MappingConfig().keyframe.max_clouds)
    parser.add_argument("--max-encodings", type=int, default=MappingConfig().keyframe.max_encodings)
    parser.add_argument("--place-recognition", default="scan_context", choices=("none", "scan_context"))
    parser.add_argument("--every", type=int, default=500, help="sample RSS every N keyframes")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--write-markdown", type=Path, default=None, help="replace '## Memory' here")
    return parser.parse_args(argv)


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


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    sequence = KittiSequence(args.data_root, args.sequence)
    voxel = MappingConfig().keyframe.voxel_size  # voxelised once here so the stream spends its time in the pipeline
    clouds = [voxel_downsample(sequence.scan(i)[:, :3].astype(float), voxel) for i in range(args.scans)]
    size = encoding_bytes(clouds[0])
    config = with_updates(
        MappingConfig(),
        {
            "keyframe.max_count": args.max_count,
            "keyframe.max_clouds": args.max_clouds,
            "keyframe.max_encodings": args.max_encodings,
            "loop.place_recognition": args.place_recognition,
            "pose_graph.enabled": False,
        },
    )  # the graph keeps every pose by design; these caps are about clouds
    pipeline = LoopClosurePipeline(
        config, lambda source, target, init: None, lambda keyframe: np.ones(size, dtype=np.uint8)
    )
    rng, samples = np.random.default_rng(0), []
    start = rss_mib()
    for i in range(args.keyframes):
        points = clouds[i % len(clouds)] + rng.normal(0, 0.02, clouds[i % len(clouds)].shape)
        events = pipeline.process_scan(i * 0.16, points, from_xyz_rpy(1.6 * i, 0, 0, 0, 0, 0))
        for keyframe in events.keyframes:  # as the verifier does: encode a snapshot, cached if still stored
            pipeline.encode_keyframe(dataclasses.replace(keyframe))
        if (i + 1) % args.every == 0:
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
        "caps": {"max_count": args.max_count, "max_clouds": args.max_clouds, "max_encodings": args.max_encodings},
    }
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    if args.write_markdown:
        command = "nice -n 10 predator-ros benchmark memory " + " ".join(shlex.quote(a) for a in argv)
        rows = [
            f"| {s['keyframes_seen']} | {s['rss_mib']:.0f} | {s['keyframes']} | {s['clouds']} | "
            f"{s['encodings']} | {s['descriptors']} |"
            for s in samples
        ]
        body = "\n".join(
            [
                f"Command:\n\n```\n{command}\n```\n",
                f"Machine: shared {os.cpu_count()}-core {platform.machine()}. RSS before the stream {start:.0f} MiB "
                f"(Python, torch and the model loaded once to size the encoding: {size / 2**20:.1f} MiB each). "
                f"Caps: max_count {args.max_count}, max_clouds {args.max_clouds}, max_encodings {args.max_encodings}; "
                f"place recognition {args.place_recognition}.\n",
                after_caps(samples, args.max_count),
                "| keyframes seen | RSS (MiB) | keyframes held | clouds | encodings | descriptors |",
                "| --- | --- | --- | --- | --- | --- |",
                *rows,
            ]
        )
        write_section(args.write_markdown, "## Memory", body)
        store("memory", result, args.write_markdown)
    return 0
