"""Make the sample bag of bags/: a short synthetic drive with low-overlap revisits, as a rosbag2.

1. generates a synthetic KITTI-format sequence (predator_ros.data.synthetic.generate_sequence, as
   predator-ros make-synthetic-kitti does),
2. mines the revisits among the scans that go into the bag and checks that at least
   --min-revisits of them have 10-60 % overlap, one of them driven in the opposite direction,
3. converts the kept scans with kitti_to_bag (voxel-downsampled, subsampled with --every),
4. writes the revisit pairs (bag message indices) next to the bag as <out>_loops.csv and prints a
   Markdown summary for bags/README.md.
Everything is deterministic from --seed.

Example (the command that made bags/sample_drive):
  predator-ros make-sample-bag --out bags/sample_drive
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from predator_ros.bags.kitti_to_bag import BagOptions, bag_size_bytes, write_bag
from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pair_io import save_pairs
from predator_ros.data.pairs import ScanPair, VoxelizedScans, label_pairs, loop_pairs
from predator_ros.data.synthetic import generate_sequence
from predator_ros.geometry.transforms import yaw_of
from predator_ros.tool import tool

OPPOSITE_HEADING_DEG = 120.0  # a revisit counts as driven the other way beyond this heading change


@dataclass
class Revisit:
    """A run of loop pairs whose query scans follow each other: one pass through a known place."""

    pairs: list[ScanPair]
    heading_change_deg: float

    @property
    def low_overlap(self) -> list[ScanPair]:
        return [p for p in self.pairs if 0.1 <= p.overlap < 0.6]

    @property
    def opposite(self) -> bool:
        return self.heading_change_deg > OPPOSITE_HEADING_DEG


def group_revisits(pairs: list[ScanPair], poses: np.ndarray, max_gap: int = 10) -> list[Revisit]:
    """Passes through known places: pairs linked when both their scans are within max_gap indices."""
    if not pairs:
        return []
    ends = np.array([(p.source, p.target) for p in pairs])
    linked = (np.abs(ends[:, None, :] - ends[None, :, :]) <= max_gap).all(axis=2)
    _, labels = connected_components(csr_matrix(linked), directed=False)
    revisits = []
    for label in np.unique(labels):
        group = sorted((p for p, k in zip(pairs, labels) if k == label), key=lambda p: (p.source, p.target))
        change = [
            abs(np.degrees(np.angle(np.exp(1j * (yaw_of(poses[p.source]) - yaw_of(poses[p.target])))))) for p in group
        ]
        revisits.append(Revisit(group, float(np.median(change))))
    return sorted(revisits, key=lambda r: r.pairs[0].source)


def summary(out: Path, counts: dict, revisits: list[Revisit], every: int) -> str:
    lines = [f"bag: {out} ({bag_size_bytes(out) / 1e6:.1f} MB)", "", "| topic | messages |", "|---|---|"]
    lines += [f"| {topic} | {n} |" for topic, n in counts.items()]
    lines += [
        "",
        "| revisit | query messages | earlier messages | heading change | pairs | overlap min / median / max "
        "| pairs at 10-60 % | lowest-overlap pair (query -> earlier: overlap) |",
        "|---" * 8 + "|",
    ]
    for n, r in enumerate(revisits, start=1):
        sources, targets = [p.source for p in r.pairs], [p.target for p in r.pairs]
        overlap = [p.overlap for p in r.pairs]
        lowest = min(r.pairs, key=lambda p: p.overlap)
        lines.append(
            f"| {n} | {min(sources)}-{max(sources)} | {min(targets)}-{max(targets)} | "
            f"{r.heading_change_deg:.0f} deg{' (opposite)' if r.opposite else ''} | {len(r.pairs)} | "
            f"{min(overlap):.2f} / {np.median(overlap):.2f} / {max(overlap):.2f} | {len(r.low_overlap)} | "
            f"{lowest.source} -> {lowest.target}: {lowest.overlap:.2f} |"
        )
    lines.append(f"\nMessage k of the bag is scan {every} k of the generated sequence.")
    return "\n".join(lines)


def command(
    out: Annotated[Path, typer.Option(help="bag folder to write")] = Path("bags/sample_drive"),
    seed: Annotated[int, typer.Option()] = 3,
    scans: Annotated[int, typer.Option(help="scans to generate (10 Hz, 1 m apart)")] = 450,
    style: Annotated[str, typer.Option(help="layout style of the synthetic world")] = "grid",
    beams: Annotated[Literal[64, 32, 16], typer.Option(help="LiDAR preset by beams")] = 32,
    every: Annotated[int, typer.Option(help="keep every k-th generated scan in the bag")] = 3,
    voxel: Annotated[float, typer.Option(help="voxel downsampling of the bag's clouds (m)")] = 0.4,
    min_revisits: Annotated[int, typer.Option(help="revisits with 10-60 % overlap pairs required")] = 2,
    loop_radius: Annotated[float, typer.Option(help="revisit: positions closer than this (m)")] = 30.0,
    loop_min_time_gap: Annotated[float, typer.Option(help="... and this far apart in time (s)")] = 5.0,
    loop_min_travel: Annotated[float, typer.Option(help="... and in distance driven (m)")] = 50.0,
    kitti_dir: Annotated[
        Path | None, typer.Option(help="keep the generated KITTI sequence here (default: temporary)")
    ] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite")] = False,
) -> int:
    if out.exists() and not overwrite:
        print(f"error: {out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2

    with tempfile.TemporaryDirectory() as tmp:
        root = kitti_dir or Path(tmp) / "kitti"
        generate_sequence(
            root,
            "00",
            seed=seed,
            num_scans=scans,
            style=style,
            lidar=beams,
            min_revisits=min_revisits,
            progress=sys.stderr.isatty(),
        )
        sequence = KittiSequence(root, "00")
        kept = np.arange(0, len(sequence), every)
        poses, times = sequence.poses[kept], sequence.times[kept]
        # Every partner within the radius, not just the nearest: the farther ones have the low overlap.
        candidates = loop_pairs(poses, times, loop_radius, loop_min_time_gap, loop_min_travel, max_per_scan=len(kept))
        scans = VoxelizedScans(lambda k: sequence.scan(int(kept[k]))[:, :3], voxel_size=0.3)
        revisits = group_revisits(label_pairs(candidates, scans, progress=sys.stderr.isatty()), poses)
        useful = [r for r in revisits if r.low_overlap]
        if len(useful) < min_revisits or not any(r.opposite for r in useful):
            print(
                f"error: seed {seed} gives {len(useful)} revisits with 10-60 % overlap "
                f"({sum(r.opposite for r in useful)} opposite); try another --seed or more --scans",
                file=sys.stderr,
            )
            return 1
        options = BagOptions(every=every, voxel=voxel)
        counts = write_bag(sequence, out, options)
    loops_path = out.with_name(out.name + "_loops.csv")
    save_pairs(loops_path, [p for r in revisits for p in r.pairs])
    print(summary(out, counts, revisits, every))
    print(f"loop pairs (bag message indices, source = later scan): {loops_path}")
    return 0


main = tool(command)
