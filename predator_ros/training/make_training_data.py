"""Generate the train/val/test synthetic KITTI sequences of a split spec, cache voxelised scans, mine pairs.

Example:
    predator-ros make-data --spec config/training_data.yaml --splits train val --jobs 2
Re-running skips finished work (resumable).
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from predator_ros.training.data_spec import SPLITS, DataSpec
from predator_ros.training.prepare import prepare_sequence


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=Path("config/training_data.yaml"), help="split spec YAML")
    parser.add_argument("--root", type=Path, default=None, help="data root (default: the spec's root)")
    parser.add_argument("--splits", nargs="+", default=list(SPLITS), choices=SPLITS, help="splits to build")
    parser.add_argument("--jobs", type=int, default=1, help="sequences prepared in parallel (default 1)")
    args = parser.parse_args(argv)
    try:
        spec = DataSpec.from_yaml(args.spec)
    except (OSError, ValueError, TypeError) as error:
        print(f"error: bad spec {args.spec}: {error}", file=sys.stderr)
        return 1
    root = args.root or Path(spec.root)
    todo = [seq for split in args.splits for seq in spec.sequences(split)]
    start = time.perf_counter()
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        for line in pool.map(prepare_sequence, [root] * len(todo), [spec] * len(todo), todo):
            print(f"[{time.perf_counter() - start:6.0f} s] {line}", flush=True)
    print(f"data ready under {root} ({time.perf_counter() - start:.0f} s)")
    return 0
