"""Odometry edges measured by ICP (mapping/odometry_edges.py): how much drift they leave, at what cost per keyframe.

    predator-ros benchmark odometry-edges --sequences 07 09 --write-markdown docs/BENCHMARKS.md

Each scan of a held-out sequence is a keyframe (07 and 09 are scanned every 2 m); odometry is the ground truth
with the simulated drift of the sweep's 3 % level (3 % scale, 0.1 deg/m heading). The edges are measured as
the node does (the keyframe cloud voxelised at 0.3 m, then at the edge voxel) for each setting of the grid,
chained with no loop, and the chain is compared with the truth: ATE after rigid alignment and the end-point
error. Also the time per keyframe of `OdometryEdges.measure` and why edges kept the odometry, if any did.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report
from predator_ros.data.kitti import KittiSequence
from predator_ros.evaluation.trajectory import Drift, DriftingOdometry, ate_rmse
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import KeyframeConfig, PoseGraphConfig
from predator_ros.mapping.odometry_edges import OdometryEdges
from predator_ros.tool import given_argv, tool

HEADING = "## Odometry edges"


def chain_run(sequence: KittiSequence, clouds: list[np.ndarray], drift: Drift, config: PoseGraphConfig) -> dict:
    odometry = DriftingOdometry(drift)
    edges, chain, seconds, sources = OdometryEdges(config), [sequence.poses[0]], [], Counter()
    for T_world_base, cloud in zip(sequence.poses, clouds):
        start = time.perf_counter()
        edge = edges.measure(cloud, odometry.step(T_world_base))
        seconds.append(time.perf_counter() - start)
        if edge is not None:
            chain.append(chain[-1] @ edge.T_previous_current)
            sources[edge.source] += 1
    positions, truth = np.array(chain)[:, :3, 3], sequence.poses[:, :3, 3]
    return {
        "chain_ate_m": ate_rmse(positions, truth),
        "end_error_m": float(np.linalg.norm(positions[-1] - truth[-1])),
        "median_ms": 1e3 * float(np.median(seconds)),
        "p95_ms": 1e3 * float(np.percentile(seconds, 95)),
        "sources": dict(sources),
    }


def run(args: SimpleNamespace) -> list[dict]:
    scale, yaw = (float(v) for v in args.drift.split(","))
    drift, rows = Drift(scale, yaw), []
    for name in args.sequences:
        sequence = KittiSequence(args.data_root, name)
        clouds = [voxel_downsample(scan[:, :3], KeyframeConfig().voxel_size) for scan in sequence]
        odometry = DriftingOdometry(drift)
        drifted = np.array([odometry.step(T) for T in sequence.poses])[:, :3, 3]
        length = float(np.sum(np.linalg.norm(np.diff(sequence.poses[:, :3, 3], axis=0), axis=1)))
        for voxel, local_map in itertools.product(args.voxels, args.local_maps):
            config = PoseGraphConfig(edge_icp_voxel_size=voxel, edge_local_map_keyframes=local_map)
            row = {"sequence": name, "keyframes": len(sequence), "length_m": length, "voxel": voxel}
            row |= {"local_map": local_map, "odometry_ate_m": ate_rmse(drifted, sequence.poses[:, :3, 3])}
            rows.append(row | chain_run(sequence, clouds, drift, config))
            print(json.dumps(rows[-1]), flush=True)
    return rows


def section(rows: list[dict]) -> str:
    default = PoseGraphConfig()
    lines = [
        f"Defaults: edge voxel "
        f"{default.edge_icp_voxel_size:g} m, local map {default.edge_local_map_keyframes} keyframes",
        "",
        "| sequence | keyframes | length m | edge voxel m | local map keyframes | odometry ATE m | chain ATE m "
        "| end error m | median ms | p95 ms | edges kept from odometry |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        kept = ", ".join(f"{k}: {v}" for k, v in r["sources"].items() if k != "icp") or "none"
        lines.append(
            f"| {r['sequence']} | {r['keyframes']} | {r['length_m']:.0f} | {r['voxel']:g} | {r['local_map']} | "
            f"{r['odometry_ate_m']:.2f} | {r['chain_ate_m']:.2f} | {r['end_error_m']:.2f} | {r['median_ms']:.0f} | "
            f"{r['p95_ms']:.0f} | {kept} |"
        )
    return "\n".join(lines) + "\n"


def command(
    data_root: Annotated[Path, typer.Option()] = Path("runs/data/synthetic_kitti"),
    sequences: Annotated[list[str], typer.Option()] = ("07", "09"),
    drift: Annotated[str, typer.Option(help="SCALE,YAW_DEG_PER_M of the simulated odometry")] = "0.03,0.1",
    voxels: Annotated[list[float], typer.Option(help="edge_icp_voxel_size values")] = (0.5, 1.0),
    local_maps: Annotated[list[int], typer.Option(help="edge_local_map_keyframes values")] = (1, 5, 10),
    out: Annotated[Path, typer.Option()] = Path("runs/benchmark_odometry_edges.json"),
    write_markdown: Annotated[Path | None, typer.Option()] = None,
) -> int:
    report = Report("benchmark odometry-edges", given_argv())
    rows = run(SimpleNamespace(**locals()))  # the options, as run() reads them
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    text = report.section(section(rows), intro=(__doc__ or "").split("\n\n", 2)[2])
    if write_markdown:
        report.write(write_markdown, HEADING, text, "odometry_edges", rows)
    print(text)
    return 0


main = tool(command, lists=("--sequences", "--voxels", "--local-maps"))

if __name__ == "__main__":
    sys.exit(main())
