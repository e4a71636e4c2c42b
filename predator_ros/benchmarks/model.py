"""Time and size the PREDATOR network: per configuration and cloud size, the parameter count, the
pyramid time and encoder time per cloud, the attention + decoder time per pair, one training step
(forward + losses + backward) per pair and the peak memory (max RSS of a fresh process).

Clouds are LiDAR scans, range-cropped (several scans merged in the first scan's frame when one is
too small) so that they voxelise to the requested number of points. Without --kitti-root a small
synthetic sequence is generated first (predator_ros.data.synthetic, fixed seed).

    predator-ros benchmark model --threads 2
    predator-ros benchmark model --configs cpu_lean --sizes 20000 --train-sizes 20000
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report
from predator_ros.tool import chosen, given_argv, tool

SYNTHETIC = {"seed": 3, "num_scans": 8, "style": "suburb", "scan_spacing": 3.0}


def synthetic_root(directory: Path) -> Path:
    from predator_ros.data.synthetic import generate_sequence

    generate_sequence(directory, "00", progress=False, **SYNTHETIC)
    return directory


def cloud_of_size(sequence, first: int, voxels: int, voxel_size: float) -> np.ndarray:
    """Raw points (first scan's frame, shuffled) within the range that holds `voxels` voxels of V."""
    from predator_ros.geometry.pyramid import clean_cloud
    from predator_ros.geometry.transforms import invert, transform_points
    from predator_ros.geometry.voxel import voxel_downsample

    T_first_world = invert(sequence.poses[first])
    parts = []
    for index in range(first, len(sequence)):
        parts.append(transform_points(T_first_world @ sequence.poses[index], sequence.scan(index)[:, :3].astype(float)))
        raw = clean_cloud(np.concatenate(parts))
        kept = voxel_downsample(raw, voxel_size)
        if len(kept) >= voxels:
            limit = np.sort(np.linalg.norm(kept, axis=1))[voxels - 1]
            cloud = raw[np.linalg.norm(raw, axis=1) <= limit]
            return cloud[np.random.default_rng(first).permutation(len(cloud))]
    raise SystemExit(f"the sequence is too small for {voxels} voxels; pass a bigger --kitti-root")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def best_time(function, repeats: int):
    result, times = None, []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return result, min(times)


def measure(args: SimpleNamespace) -> dict:
    """One (config, size) in this process; returns the numbers as a dict."""
    import torch

    from predator_ros.data.kitti import KittiSequence
    from predator_ros.geometry.transforms import invert
    from predator_ros.model import ModelConfig, PredatorLoss, PredatorModel

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = getattr(ModelConfig, args.config)().replace(max_range=None)  # the crop sets the size
    sequence = KittiSequence(args.kitti_root, args.sequence)
    source = cloud_of_size(sequence, args.first + args.gap, args.size, cfg.voxel_size)
    target = cloud_of_size(sequence, args.first, args.size, cfg.voxel_size)
    T_target_source = invert(sequence.poses[args.first]) @ sequence.poses[args.first + args.gap]
    model = PredatorModel(cfg)
    baseline = peak_rss_mb()
    with torch.inference_mode():
        model(source, target)  # warm-up
        pyramids, pyramid_s = best_time(
            lambda: (model.build_pyramid(source), model.build_pyramid(target)), args.repeats
        )
        encoded, encode_s = best_time(lambda: [model.encode(p) for p in pyramids], args.repeats)
        _, match_s = best_time(lambda: model.match(*encoded), args.repeats)
    inference_peak = peak_rss_mb()
    row = {
        "config": args.config,
        "params": model.num_parameters(),
        "size": args.size,
        "raw": [len(source), len(target)],
        "voxels": [len(p.points[0]) for p in pyramids],
        "superpoints": [len(p.points[-1]) for p in pyramids],
        "pyramid_s": pyramid_s / 2,
        "encode_s": encode_s / 2,
        "match_s": match_s,
        "baseline_mb": baseline,
        "inference_peak_mb": inference_peak,
    }
    if args.train:
        loss = PredatorLoss(cfg.loss, matchability_enabled=True, seed=0)

        def step():
            model.zero_grad(set_to_none=True)
            losses = loss(model(source, target), T_target_source)
            losses["total"].backward()
            return losses

        _, row["train_step_s"] = best_time(step, max(1, args.repeats - 1))
        row["train_peak_mb"] = peak_rss_mb()
    return row


def markdown(rows: list[dict]) -> str:
    lines = [
        "| config | params | raw points | voxels/cloud | superpoints | pyramid s/cloud | encoder s/cloud | "
        "pyramid+encoder s/cloud | attention+decoder s/pair | train step s/pair | peak RSS MB infer (train) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        train = f"{r['train_step_s']:.2f}" if "train_step_s" in r else "-"
        peak = f"{r['inference_peak_mb']:.0f}" + (f" ({r['train_peak_mb']:.0f})" if "train_peak_mb" in r else "")
        lines.append(
            f"| {r['config']} | {r['params'] / 1e6:.2f} M | {r['raw'][0] // 1000} k / {r['raw'][1] // 1000} k | "
            f"{r['voxels'][0]} / {r['voxels'][1]} | "
            f"{r['superpoints'][0]} / {r['superpoints'][1]} | {r['pyramid_s']:.3f} | {r['encode_s']:.3f} | "
            f"{r['pyramid_s'] + r['encode_s']:.3f} | {r['match_s']:.3f} | {train} | {peak} |"
        )
    return "\n".join(lines)


def command(
    configs: Annotated[list[str], typer.Option()] = ("cpu_lean", "kitti_paper"),
    sizes: Annotated[list[int], typer.Option(help="voxels per cloud")] = (5000, 10000, 20000, 40000),
    train_sizes: Annotated[list[str], typer.Option(help="sizes that also time a training step")] = ("20000",),
    threads: Annotated[int, typer.Option(help="torch threads (KD-trees use all cores)")] = 2,
    repeats: Annotated[int, typer.Option(help="best of this many runs")] = 3,
    kitti_root: Annotated[
        Path | None, typer.Option(help="KITTI-format dataset root (default: generate a synthetic one)")
    ] = None,
    sequence: Annotated[str, typer.Option()] = "00",
    first: Annotated[int, typer.Option(help="target scan index")] = 0,
    gap: Annotated[int, typer.Option(help="source scan = target + gap")] = 2,
    # The child process that measures one (config, size):
    worker: Annotated[bool, typer.Option("--worker", hidden=True)] = False,
    config: Annotated[str | None, typer.Option(hidden=True)] = None,
    size: Annotated[int | None, typer.Option(hidden=True)] = None,
    train: Annotated[bool, typer.Option("--train", hidden=True)] = False,
) -> int:
    args = SimpleNamespace(**locals())  # the options, as measure() reads them
    if worker:
        print(json.dumps(measure(args)))
        return 0
    report = Report("benchmark model", given_argv())
    train_sizes = [int(value) for value in chosen(train_sizes)]
    with tempfile.TemporaryDirectory() as scratch:
        root = kitti_root or synthetic_root(Path(scratch))
        rows = []
        for preset in configs:
            for size in sizes:
                options = {"--config": preset, "--size": size, "--threads": threads, "--repeats": repeats}
                options |= {"--kitti-root": root, "--sequence": sequence, "--first": first, "--gap": gap}
                child = [sys.executable, "-m", __name__, "--worker", *(str(v) for o in options.items() for v in o)]
                if size in train_sizes:
                    child.append("--train")
                done = subprocess.run(child, capture_output=True, text=True)
                if done.returncode != 0:
                    print(f"{preset} @ {size}: failed\n{done.stderr}", file=sys.stderr)
                    continue
                rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
                print(markdown(rows[-1:]).splitlines()[-1], flush=True)
    data = kitti_root or f"synthetic {SYNTHETIC}"
    print("\n" + report.section(markdown(rows), f"Torch threads {threads}; data: {data}."))
    return 0


main = tool(command, lists=("--configs", "--sizes", "--train-sizes"))

if __name__ == "__main__":  # the --worker child process
    sys.exit(main())
