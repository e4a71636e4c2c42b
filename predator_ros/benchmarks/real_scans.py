"""Registration on the few real scans of ../shared/real: PREDATOR at the defaults, FPFH+RANSAC and ICP from identity.

    predator-ros benchmark real-scans --write-markdown docs/BENCHMARKS.md

Pairs: the HDL-32E pair against its reference; pairs of the HDL-64E drive (22 scans) at increasing separation,
against the KISS-ICP poses refined by point-to-plane ICP (an estimate, not ground truth); all 15 pairs of the 6
consecutive KITTI scans, against consecutive ICP steps chained and refined by ICP (also an estimate). The later
scan is the source. The clouds are the raw scans; each method voxelises them as it does in the node.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.registration import markdown_table
from predator_ros.benchmarks.results import Report, link
from predator_ros.data.real_scans import CREDITS, DEFAULT_REAL_DIR, HDL32_PAIR, real_dir
from predator_ros.evaluation.real_scans import real_scan_pairs, separation
from predator_ros.evaluation.registration import BenchmarkPair, build_method, run_methods, summarize
from predator_ros.registration import METHODS
from predator_ros.tool import chosen, given_argv, tool

HEADING = "## Real scans"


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
    pairs, clouds, drive_length = real_scan_pairs(real_dir(real_dir_), pairs_per_bin)
    hdl32 = clouds[HDL32_PAIR]
    built = {name: build_method(name, weights) for name in chosen(methods, METHODS, "--methods")}
    for method in built.values():  # the first call loads the model and starts threads: not a pair's time
        method.register(hdl32[0], hdl32[1])
    records = run_methods(pairs, lambda name, index: clouds[name][index], built, not no_progress)
    rows = summarize(records)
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

if __name__ == "__main__":
    sys.exit(main())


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
