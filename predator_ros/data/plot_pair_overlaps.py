"""Histogram (PNG) of the overlap of KITTI-protocol and loop pairs of a KITTI-format sequence.

Mines the pairs with predator_ros.data.pair_mining (every pair kept, '<10' included, unless
--min-overlap is given), writes the PNG, optionally the pair list, and prints the bucket counts as
a Markdown table.

Example:
  predator-ros plot pair-overlaps /tmp/synth 00 docs/images/pair_overlaps.png \
      --kitti-stride 2 --pairs-out /tmp/synth/pairs_00.csv
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.data.kitti import KittiFormatError, KittiSequence
from predator_ros.data.pair_io import save_pairs
from predator_ros.data.pair_mining import PairMiningConfig, bucket_counts, mine_pairs
from predator_ros.data.pairs import BUCKETS
from predator_ros.tool import tool

KIND_LABELS = {"kitti10m": "KITTI protocol (>= 10 m apart)", "loop": "loop (revisit)"}
KIND_COLORS = {"kitti10m": "tab:blue", "loop": "tab:orange"}


def plot_overlaps(pairs, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = bucket_counts(pairs)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    bins = np.linspace(0.0, 1.0, 41)
    kinds = list(counts)
    ax.hist(
        [[p.overlap for p in pairs if p.kind == k] for k in kinds],
        bins=bins,
        stacked=True,
        color=[KIND_COLORS.get(k, "gray") for k in kinds],
        label=[f"{KIND_LABELS.get(k, k)}: " + ", ".join(f"{b} {n}" for b, n in counts[k].items()) for k in kinds],
    )
    top = ax.get_ylim()[1]
    for edge, name in zip((0.0, 0.1, 0.3, 0.6), BUCKETS):
        ax.axvline(edge, color="k", linestyle="--", linewidth=0.8)
        ax.text(edge + 0.01, top * 0.97, f"{name} %", va="top", fontsize=9)
    ax.set(xlim=(0, 1), xlabel="overlap ratio (Eq. 1, relative to the source scan)", ylabel="pairs", title=title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, frameon=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def markdown_table(pairs) -> str:
    counts = bucket_counts(pairs)
    lines = ["| kind | " + " | ".join(BUCKETS) + " | total |", "|---" * (len(BUCKETS) + 2) + "|"]
    for kind, row in counts.items():
        lines.append(f"| {kind} | " + " | ".join(str(n) for n in row.values()) + f" | {sum(row.values())} |")
    return "\n".join(lines)


def command(
    root: Annotated[Path, typer.Argument(help="KITTI odometry root (holds sequences/ and poses/)")],
    sequence_name: Annotated[str, typer.Argument(metavar="SEQUENCE", help="sequence name, e.g. 00")],
    output: Annotated[Path, typer.Argument(help="PNG to write")],
    config_file: Annotated[
        Path | None, typer.Option("--config", help="PairMiningConfig YAML (the options below override it)")
    ] = None,
    voxel: Annotated[float | None, typer.Option(help="voxel size of the overlap computation (default 0.3)")] = None,
    kitti_stride: Annotated[
        int | None, typer.Option(help="a KITTI pair every k scans (default: disjoint pairs)")
    ] = None,
    loop_radius: Annotated[float | None, typer.Option(help="revisit radius in m (default 30)")] = None,
    loop_max_per_scan: Annotated[int | None, typer.Option(help="loop pairs per query scan (default 3)")] = None,
    min_overlap: Annotated[float | None, typer.Option(help="drop pairs below this overlap (default: keep all)")] = None,
    pairs_out: Annotated[Path | None, typer.Option(help="also save the pairs (.csv or .json)")] = None,
) -> int:

    config = PairMiningConfig.from_yaml(config_file) if config_file else PairMiningConfig(min_overlap=None)
    overrides = {
        "voxel_size": voxel,
        "kitti_stride": kitti_stride,
        "loop_radius": loop_radius,
        "loop_max_per_scan": loop_max_per_scan,
        "min_overlap": min_overlap,
    }
    config = config.replace(**{k: v for k, v in overrides.items() if v is not None})
    try:
        sequence = KittiSequence(root, sequence_name)
    except KittiFormatError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if sequence.poses is None:
        print(f"error: sequence {sequence_name} has no poses file, so no pairs can be labelled", file=sys.stderr)
        return 2
    pairs = mine_pairs(sequence.poses, sequence.times, lambda i: sequence.scan(i)[:, :3], config)
    if not pairs:
        print("error: no pairs found (is the sequence shorter than min_distance?)", file=sys.stderr)
        return 2
    plot_overlaps(
        pairs,
        output,
        f"Pair overlaps, sequence {sequence_name} ({len(sequence)} scans, V = {config.voxel_size} m)",
    )
    if pairs_out:
        save_pairs(pairs_out, pairs)
    print(markdown_table(pairs))
    print(f"wrote {output}" + (f" and {pairs_out}" if pairs_out else ""))
    return 0


main = tool(command)
