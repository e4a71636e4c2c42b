"""Benchmark results: each benchmark command writes its section of docs/BENCHMARKS.md
(`write_section`) and stores its result JSON beside it in docs/data/ (`store`); the README's results
table is rendered from those files (`results_table`, by `predator-ros docs`: predator_ros/docs.py),
and a test checks the README holds what they render, so the table cannot drift from the
measurements. A row whose result file is missing is left out.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

BENCHMARKS = "docs/BENCHMARKS.md"


def store(name: str, result, markdown: Path) -> Path:
    """Keep a benchmark's result as data/<name>.json next to the Markdown file its section went to
    (docs/BENCHMARKS.md -> docs/data/<name>.json): what the README table is made from."""
    path = Path(markdown).parent / "data" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return path


def _heading_level(line: str) -> int:
    marks = len(line) - len(line.lstrip("#"))
    return marks if marks and line[marks : marks + 1] == " " else 0


def _heading_lines(lines: list[str]) -> dict[int, int]:
    """Line index -> level of every markdown heading outside fenced code blocks."""
    headings, fenced = {}, False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and _heading_level(line):
            headings[i] = _heading_level(line)
    return headings


def replace_section(document: str, heading: str, body: str, parent: str | None = None) -> str:
    """`document` with the text under `heading` replaced up to the next heading of any level (so its
    subsections stay); when missing, the section goes at the end of section `parent` (with its
    subsections) or of the document."""
    lines = document.splitlines(keepends=True)
    headings = _heading_lines(lines)
    section = f"{heading}\n\n{body.strip()}\n\n"
    start = next((i for i in headings if lines[i].rstrip() == heading), None)
    if start is not None:
        end = next((i for i in headings if i > start), len(lines))
        return "".join(lines[:start]) + section + "".join(lines[end:])
    top = next((i for i in headings if parent is not None and lines[i].rstrip() == parent), None)
    if top is None:
        return document.rstrip() + "\n\n" + section
    end = next((i for i, level in headings.items() if i > top and level <= headings[top]), len(lines))
    return "".join(lines[:end]).rstrip() + "\n\n" + section + "".join(lines[end:])


def write_section(markdown: Path, heading: str, body: str, parent: str | None = None) -> None:
    """Replace the section `heading` of a Markdown file (made when missing), as replace_section."""
    markdown = Path(markdown)
    document = markdown.read_text() if markdown.is_file() else "# Benchmarks\n"
    markdown.write_text(replace_section(document, heading, body, parent))


def _link(section: str) -> str:
    return f"[{section}]({BENCHMARKS}#{section.lower().replace(' ', '-')})"


def _registration(data: dict) -> list[tuple[str, str, str]]:
    rows = {(row["method"], row["group"]): row for row in data["rows"]}

    def recall(method: str, group: str) -> str:
        row = rows.get((method, group))
        return (
            "n/a"
            if row is None
            else f"{row['recall_ransac']:.2f} ({round(row['recall_ransac'] * row['pairs'])}/{row['pairs']})"
        )

    method = "predator"
    return [
        (
            "registration recall at 10-30 % overlap (RTE < 2 m, RRE < 5 deg, no ICP)",
            recall(method, "overlap 10-30"),
            _link("Registration"),
        ),
        ("below 20 % overlap", recall(method, "overlap <20"), _link("Registration")),
        (
            "30-60 % / > 60 % / KITTI 10 m",
            " / ".join(recall(method, group).split(" ")[0] for group in ("overlap 30-60", "overlap >60", "kitti10m")),
            _link("Registration"),
        ),
    ]


def _acceptance(data: dict) -> list[tuple[str, str, str]]:
    import numpy as np

    from predator_ros.benchmarks.acceptance_calibration import score
    from predator_ros.mapping.config import AcceptanceConfig

    # The shipped defaults: a test checks they are what the calibration picks from these records.
    records = [{k: np.nan if v is None else v for k, v in record.items()} for record in data["records"]]
    scores = score(records, AcceptanceConfig())
    accepted = sum(s["accepted"] for s in scores.values())
    precision = sum(s["correct"] for s in scores.values()) / accepted
    kinds = [r["kind"] for r in records if r["hypothesis"] == "prior_free"]
    return [
        (
            f"acceptance on {kinds.count('positive')} positives and {len(kinds) - kinds.count('positive')} hard "
            f"negatives",
            f"precision {precision:.2f}, recall {scores['prior_free']['recall']:.2f} (prior-free), "
            f"{scores['from_prior']['recall']:.2f} (from-prior)",
            _link("Acceptance"),
        )
    ]


def _place_recognition(data: dict) -> list[tuple[str, str, str]]:
    scan_context = [row for row in data["rows"] if row["method"] == "scan_context"]
    worst = min(row["all"][1] for row in scan_context)  # recall@5 at the worst drift level, no prior included
    cost_ms = data["costs"]["scan_context"][4][0]  # total CPU time, median
    return [
        (
            "place recognition: a true revisit in the top 5",
            f"{worst:.2f} of revisit keyframes at any drift (no prior included), {cost_ms:.0f} ms CPU per keyframe",
            _link("Place recognition"),
        )
    ]


def _drift_sweep(rows: list[dict]) -> list[tuple[str, str, str]]:
    bags, drifts = sorted({row["bag"] for row in rows}), sorted({row["drift"] for row in rows})
    predator = [row for row in rows if row["method"] == "predator"]
    icp = [row for row in rows if row["method"] == "icp" and row["drift"] >= 0.03]
    at_3 = [row for row in predator if row["drift"] == 0.03]
    ate = " and ".join(f"{row['ate_odometry_rmse_m']:.1f} -> {row['ate_corrected_rmse_m']:.2f} m" for row in at_3)
    events = sum(row["revisit_events_found"] for row in at_3), sum(row["revisit_events"] for row in at_3)
    text = (
        f"PREDATOR: {sum(r['false_positives'] for r in predator)} false loops in "
        f"{sum(r['accepted'] for r in predator)} accepted; at 3 %: revisit events closed {events[0]}/{events[1]},"
        f" ATE {ate}"
    )
    if icp:
        false = [row["false_positives"] for row in icp]
        text += (
            f". ICP from the prior: {min(false)}-{max(false)} false loops per run from 3 % on"
            if max(false)
            else ". ICP from the prior: no false loop either (the re-measured odometry edges keep its prior good)"
        )
    levels = "/".join(f"{100 * d:g}" for d in drifts)
    return [
        (
            f"drift sweep, {len(bags)} drives, {levels} % drift, each method its own pose graph",
            text,
            _link("Drift sweep"),
        )
    ]


def _replay(runs: dict) -> list[tuple[str, str, str]]:
    rows = []
    for key, run in sorted(runs.items()):  # "SCALE,YAW_DEG_PER_M [KEY=VALUE ...]": drift and --set of the run
        drift, *settings = key.split(" ")
        methods, ate = run["methods"], run["ate"]
        ours, icp = methods["predator"], methods.get("icp")
        text = (
            f"PREDATOR {ours['correct']}/{ours['verified']} correct, {ours['revisit_events_found']}/"
            f"{ours['revisit_events']} revisits, ATE {ate['odometry_rmse_m']:.2f} -> {ate['corrected_rmse_m']:.2f} m"
        )
        if icp is not None:
            text += f"; ICP from the prior {icp['correct']}/{icp['verified']}"
        scale, yaw = (float(v) for v in drift.split(","))
        label = f"sample bag (`make demo`), odometry drift {100 * scale:g} % and {yaw:g} deg/m"
        rows.append((label + "".join(f", `{setting}`" for setting in settings), text, _link("Replay")))
    return rows


def _relocalization(data: dict) -> list[tuple[str, str, str]]:
    summary = data["summary"]
    inside = [query["wall_s"] for query in data["inside"]]
    return [
        (
            f"relocalization in a {summary['keyframes']}-keyframe map, no prior",
            f"{summary['success']}/{summary['inside']} in-map scans found within 0.5 m / 2 deg "
            f"({summary['inside_wrong']} at a wrong pose), {summary['not_found']}/{summary['outside']} scans of "
            f"another world not found; in-map queries {summary['inside_wall_s_median']:.2f} s median, "
            f"{max(inside):.2f} s max, the slowest query {summary['wall_s']['max']:.1f} s (2 cores, load "
            f"{summary['load_average']['start']:.1f})",
            _link("Relocalization"),
        )
    ]


def _multi_session(drives: list[dict]) -> list[tuple[str, str, str]]:
    events, closed = sum(d["events"] for d in drives), sum(d["closed"] for d in drives)
    false = sum(d["false"] for d in drives)
    return [
        (
            f"second session with no prior, {len(drives)} held-out drives",
            f"inter-session revisit events closed {closed}/{events}, {false} false loops",
            _link("Multi-session"),
        )
    ]


def _batch(data: dict) -> list[tuple[str, str, str]]:
    ray = {run["workers"]: run for run in data["runs"] if run["ray"]}
    text = f"loops identical to the serial run: {'yes' if data['identical'] else 'NO'}"
    if {1, 2} <= set(ray):
        text += (
            f"; 2 workers {ray[1]['wall_s'] / ray[2]['wall_s']:.2f}x the 1-worker run "
            f"(load {ray[2]['load']:.1f} on 2 cores)"
        )
    return [(f"batch on Ray, {data['bags']} bags", text, _link("Batch on Ray"))]


def _real_scans(data: dict) -> list[tuple[str, str, str]]:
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
            _link("Real scans"),
        )
    ]


FORMATTERS: dict[str, Callable] = {
    "registration": _registration,
    "acceptance_calibration": _acceptance,
    "place_recognition": _place_recognition,
    "drift_sweep": _drift_sweep,
    "replay": _replay,
    "relocalization": _relocalization,
    "multi_session": _multi_session,
    "batch": _batch,
    "real_scans": _real_scans,
}


def results_table(data_dir: Path) -> str:
    lines = ["| what | result | section |", "|---|---|---|"]
    for name, formatter in FORMATTERS.items():
        path = Path(data_dir) / f"{name}.json"
        if path.is_file():
            lines += [
                f"| {what} | {result} | {section} |"
                for what, result, section in formatter(json.loads(path.read_text()))
            ]
    return "\n".join(lines)
