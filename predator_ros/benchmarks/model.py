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

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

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


def measure(args) -> dict:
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=["cpu_lean", "kitti_paper"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[5000, 10000, 20000, 40000], help="voxels per cloud")
    parser.add_argument(
        "--train-sizes", nargs="*", type=int, default=[20000], help="sizes that also time a training step"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads (KD-trees use all cores)")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--kitti-root", type=Path, help="KITTI-format dataset root (default: generate a synthetic one)")
    parser.add_argument("--sequence", default="00")
    parser.add_argument("--first", type=int, default=0, help="target scan index")
    parser.add_argument("--gap", type=int, default=2, help="source scan = target + gap")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--config", help=argparse.SUPPRESS)
    parser.add_argument("--size", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--train", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(args)))
        return
    with tempfile.TemporaryDirectory() as scratch:
        root = args.kitti_root or synthetic_root(Path(scratch))
        rows = []
        for config in args.configs:
            for size in args.sizes:
                command = [
                    sys.executable,
                    "-m",
                    __name__,
                    "--worker",
                    "--config",
                    config,
                    "--size",
                    str(size),
                    "--threads",
                    str(args.threads),
                    "--repeats",
                    str(args.repeats),
                    "--kitti-root",
                    str(root),
                    "--sequence",
                    args.sequence,
                    "--first",
                    str(args.first),
                    "--gap",
                    str(args.gap),
                ]
                if size in args.train_sizes:
                    command.append("--train")
                done = subprocess.run(command, capture_output=True, text=True)
                if done.returncode != 0:
                    print(f"{config} @ {size}: failed\n{done.stderr}", file=sys.stderr)
                    continue
                rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
                print(markdown(rows[-1:]).splitlines()[-1], flush=True)
    load = os.getloadavg()
    print(
        f"\n{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch threads {args.threads}, "
        f"load average at end {load[0]:.1f}; data: {args.kitti_root or f'synthetic {SYNTHETIC}'}\n"
    )
    print(markdown(rows))


if __name__ == "__main__":  # the --worker child process
    main()
