"""Registration on the few real scans of ../shared/real: PREDATOR at the defaults, FPFH+RANSAC and ICP from identity.

    predator-ros benchmark real-scans --write-markdown docs/BENCHMARKS.md

Pairs: the HDL-32E pair against its reference; pairs of the HDL-64E drive (22 scans) at increasing separation,
against the KISS-ICP poses refined by point-to-plane ICP (an estimate, not ground truth); all 15 pairs of the 6
consecutive KITTI scans, against consecutive ICP steps chained and refined by ICP (also an estimate). The later
scan is the source. The clouds are the raw scans; each method voxelises them as it does in the node.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.registration import markdown_table
from predator_ros.benchmarks.results import Report, link
from predator_ros.data.kitti import read_poses
from predator_ros.data.pairs import ScanPair, overlap_ratio, refine_ground_truth, relative_transform
from predator_ros.data.real_scans import CREDITS, DEFAULT_REAL_DIR, DRIVE, HDL32_PAIR, KITTI_6, load_scans, real_dir
from predator_ros.evaluation.registration import BenchmarkPair, build_method, run_methods, summarize
from predator_ros.registration import METHODS, IcpPointToPlane, RegistrationConfig
from predator_ros.tool import given_argv, tool, values

HEADING = "## Real scans"
SEPARATION_BINS = (0.0, 3.0, 6.0, 9.0, 12.0, 15.0, 18.0)  # m between the drive's scans; it is 17 m long


def xyz(scans: list[np.ndarray]) -> list[np.ndarray]:
    return [scan[:, :3].astype(np.float64) for scan in scans]


def _pair(source: int, target: int, T_target_source: np.ndarray, clouds: list[np.ndarray], group: str, name: str):
    overlap = overlap_ratio(clouds[source], clouds[target], T_target_source)
    return BenchmarkPair(name, ScanPair(source, target, T_target_source, overlap, "real").labelled(overlap), (group,))


def drive_pairs(clouds: list[np.ndarray], poses: np.ndarray, per_bin: int) -> list[BenchmarkPair]:
    """Up to `per_bin` pairs per separation bin, spread evenly over the drive; references refined by ICP."""
    chosen = []
    for low, high in zip(SEPARATION_BINS[:-1], SEPARATION_BINS[1:]):
        candidates = [
            (target, source)
            for target in range(len(poses))
            for source in range(target + 1, len(poses))
            if low <= np.linalg.norm(poses[source, :3, 3] - poses[target, :3, 3]) < high
        ]
        if not candidates:
            continue
        picks = np.unique(np.linspace(0, len(candidates) - 1, min(per_bin, len(candidates))).round().astype(int))
        for target, source in (candidates[k] for k in picks):
            T = refine_ground_truth(clouds[source], clouds[target], relative_transform(poses, source, target))
            chosen.append(_pair(source, target, T, clouds, f"drive {low:g}-{high:g} m", DRIVE))
    return chosen


def chained_icp_poses(clouds: list[np.ndarray]) -> np.ndarray:
    """T_scan0_scan_i from point-to-plane ICP between consecutive scans (from identity: they are < 1 m apart)."""
    icp = IcpPointToPlane(RegistrationConfig())
    poses = [np.eye(4)]
    for previous, current in zip(clouds[:-1], clouds[1:]):
        poses.append(poses[-1] @ icp.register(current, previous).T_target_source)
    return np.array(poses)


def kitti_pairs(clouds: list[np.ndarray]) -> list[BenchmarkPair]:
    poses = chained_icp_poses(clouds)
    return [
        _pair(
            source,
            target,
            refine_ground_truth(clouds[source], clouds[target], relative_transform(poses, source, target)),
            clouds,
            "KITTI 6 scans",
            KITTI_6,
        )
        for target in range(len(clouds))
        for source in range(target + 1, len(clouds))
    ]


def separation(pair: ScanPair) -> float:
    return float(np.linalg.norm(pair.T_target_source[:3, 3]))


def section(pairs: list[BenchmarkPair], records: list[dict], rows: list[dict], drive_length: float) -> str:
    groups = list(dict.fromkeys(g for p in pairs for g in p.groups))
    rows = sorted(rows, key=lambda r: (groups.index(r["group"]), list(METHODS).index(r["method"])))
    described = []
    for group in groups:
        mine = [p.pair for p in pairs if group in p.groups]
        gaps, overlaps = [separation(p) for p in mine], [p.overlap for p in mine]
        described.append(
            f"| {group} | {len(mine)} | {min(gaps):.1f}-{max(gaps):.1f} | {100 * min(overlaps):.0f}-"
            f"{100 * max(overlaps):.0f} |"
        )
    solved = {}
    for record in records:
        solved.setdefault(record["method"], []).append(record["refined"]["success"])
    summary = ", ".join(f"{name} {sum(ok)}/{len(ok)}" for name, ok in solved.items())
    return "\n".join(
        [
            f"Registered (KITTI criteria, each method at its defaults, refined by ICP): {summary}.",
            "",
            f"**A small set**: {len(pairs)} pairs from 30 real scans of three recordings, far too few to rank methods "
            f"by a few points; it shows whether the shipped weights and defaults work on real sensors at all. "
            f"The HDL-64E drive is only {drive_length:.0f} m long (by its KISS-ICP poses), so its pairs are at most "
            f"that far apart and overlap a lot; the separations of the issue's targets (30-40 m) are not in it.",
            "",
            (__doc__ or "").split("\n\n", 2)[2].strip(),
            "",
            f"Data (../shared/real, not in this repository; credit): {CREDITS}.",
            "",
            "| pairs | count | separation m | overlap % |",
            "|---|---|---|---|",
            *described,
            "",
            "RR: registration recall (RTE < 2 m, RRE < 5 deg); RTE/RRE: means over the successes. 'PREDATOR at the "
            "defaults' is the '+ICP' column (RegistrationConfig's refinement is point-to-plane ICP); the first columns "
            "are its robust estimate alone. ICP starts from identity and has only the '+ICP' columns. Against an "
            "ICP-refined reference a few cm of RTE are the reference's own uncertainty, and the ICP rows are not "
            "independent of it: they show where ICP from identity still converges. Times are medians per pair on the "
            "machine above; with other jobs on it compare them within this table only.",
            "",
            markdown_table(rows),
        ]
    )


def command(
    real_dir_: Annotated[Path, typer.Option("--real-dir", help="folder of the real scans")] = DEFAULT_REAL_DIR,
    methods: Annotated[list[str], typer.Option(help=f"of {', '.join(METHODS)}")] = ("predator", "fpfh_ransac", "icp"),
    pairs_per_bin: Annotated[int, typer.Option(help="drive pairs per separation bin at most")] = 4,
    weights: Annotated[str | None, typer.Option(help="PREDATOR checkpoint (default: the shipped weights)")] = None,
    out: Annotated[Path, typer.Option()] = Path("runs/benchmark_real_scans.json"),
    write_markdown: Annotated[Path | None, typer.Option()] = None,
    no_progress: Annotated[bool, typer.Option("--no-progress")] = False,
) -> int:
    report = Report("benchmark real-scans", given_argv())
    folder = real_dir(real_dir_)
    drive = xyz(load_scans(folder / f"{DRIVE}.npz"))
    drive_poses = read_poses(folder / f"{DRIVE}_poses_kiss_icp.txt")
    hdl32 = xyz(load_scans(folder / f"{HDL32_PAIR}.npz"))
    kitti = xyz(load_scans(folder / f"{KITTI_6}.npz"))
    clouds = {DRIVE: drive, HDL32_PAIR: hdl32, KITTI_6: kitti}
    pairs = [
        _pair(0, 1, np.loadtxt(folder / f"{HDL32_PAIR}_T_target_source.txt"), hdl32, "HDL-32E pair", HDL32_PAIR),
        *drive_pairs(drive, drive_poses, pairs_per_bin),
        *kitti_pairs(kitti),
    ]
    built = {name: build_method(name, weights) for name in values(methods, METHODS, "--methods")}
    for method in built.values():  # the first call loads the model and starts threads: not a pair's time
        method.register(hdl32[0], hdl32[1])
    records = run_methods(pairs, lambda name, index: clouds[name][index], built, not no_progress)
    rows = summarize(records)
    drive_length = float(np.linalg.norm(np.diff(drive_poses[:, :3, 3], axis=0), axis=1).sum())
    result = {
        "pairs": [
            {
                "data": p.sequence,
                "group": p.groups[0],
                "source": p.pair.source,
                "target": p.pair.target,
                "separation_m": separation(p.pair),
                "overlap": p.pair.overlap,
            }
            for p in pairs
        ],
        "rows": rows,
        "records": records,
        "drive_length_m": drive_length,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    summary, body = section(pairs, records, rows, drive_length).split("\n\n", 1)
    text = report.section(body, intro=summary)
    if write_markdown:
        report.write(write_markdown, HEADING, text, "real_scans", {k: v for k, v in result.items() if k != "records"})
    print(text)
    return 0


main = tool(command, lists=("--methods",))


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
    solved: dict[str, list[int]] = {}
    for row in data["rows"]:  # each pair is in one group
        counts = solved.setdefault(row["method"], [0, 0])
        counts[0] += round(row["recall_refined"] * row["pairs"])
        counts[1] += row["pairs"]
    names = {"predator": "PREDATOR", "fpfh_ransac": "FPFH+RANSAC", "icp": "ICP from identity"}
    return [
        (
            f"real scans (a small set): {len(data['pairs'])} pairs of an HDL-32E pair, a "
            f"{data['drive_length_m']:.0f} m HDL-64E drive and 6 KITTI scans, RTE < 2 m, RRE < 5 deg",
            ", ".join(f"{names.get(method, method)} {ok}/{total}" for method, (ok, total) in solved.items()),
            link("Real scans"),
        )
    ]
