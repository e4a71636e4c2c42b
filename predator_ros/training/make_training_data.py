"""Generate the train/val/test synthetic KITTI sequences of a split spec, cache voxelised scans, mine pairs.

Example:
    predator-ros make-data --spec config/training_data.yaml --splits train val --jobs 2
Re-running skips finished work (resumable).
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.tool import chosen, tool
from predator_ros.training.data_spec import SPLITS, DataSpec
from predator_ros.training.prepare import prepare_sequence


def command(
    spec_path: Annotated[Path, typer.Option("--spec", help="split spec YAML")] = Path("config/training_data.yaml"),
    root: Annotated[Path | None, typer.Option(help="data root (default: the spec's root)")] = None,
    splits: Annotated[list[str], typer.Option(help=f"splits to build, of {', '.join(SPLITS)}")] = tuple(SPLITS),
    jobs: Annotated[int, typer.Option(help="sequences prepared in parallel")] = 1,
) -> int:
    splits = chosen(splits, SPLITS, "--splits")
    try:
        spec = DataSpec.from_yaml(spec_path)
    except (OSError, ValueError, TypeError) as error:
        print(f"error: bad spec {spec_path}: {error}", file=sys.stderr)
        return 1
    root = root or Path(spec.root)
    todo = [seq for split in splits for seq in spec.sequences(split)]
    start = time.perf_counter()
    with ProcessPoolExecutor(max(1, jobs)) as pool:
        for line in pool.map(prepare_sequence, [root] * len(todo), [spec] * len(todo), todo):
            print(f"[{time.perf_counter() - start:6.0f} s] {line}", flush=True)
    print(f"data ready under {root} ({time.perf_counter() - start:.0f} s)")
    return 0


main = tool(command, lists=("--splits",))
