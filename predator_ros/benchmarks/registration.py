"""Registration benchmark: PREDATOR vs FPFH+RANSAC, ICP and GICP on held-out test pairs,
and a back-end sweep (correspondence filter, sampled points, sampling mode, robust estimator, checkpoints).

    predator-ros benchmark registration --max-pairs-per-bucket 20 \
        --out runs/benchmark_registration.json --write-markdown docs/BENCHMARKS.md
    predator-ros benchmark registration --max-pairs-per-bucket 25 --methods \
        --sweep --sweep-weights predator_ros/weights/predator_cpu_lean.pt train_state/cpu_lean/last.pt \
        --out runs/backend_sweep.json --write-markdown docs/BENCHMARKS.md

The first writes the '## Registration' section, the second its '### Back-end sweep' subsection.
Data: predator-ros make-data --spec config/training_data.yaml --splits test.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.results import Report, link, write_json
from predator_ros.evaluation.registration import (
    GENERATE_HINT,
    SWEEP_SAMPLES,
    Clouds,
    back_end_grid,
    build_method,
    group_order,
    load_weights,
    run_methods,
    run_sweep,
    select_pairs,
    summarize,
    summarize_sweep,
)
from predator_ros.registration import DEFAULT_WEIGHTS, METHODS, SAMPLING_MODES, RegistrationConfig
from predator_ros.registration.config import ESTIMATORS
from predator_ros.tool import chosen, given_argv, tool

SECTION, SWEEP_SECTION = "## Registration", "### Back-end sweep"
DEFAULT_GRID = f"mutual,union/{','.join(map(str, SWEEP_SAMPLES))}/{','.join(SAMPLING_MODES[:2])}/{','.join(ESTIMATORS)}"


def grid_spec(text: str) -> list:
    """'NN/SAMPLES/SAMPLING/ESTIMATORS' (comma lists) -> the BackEnd grid it names."""
    try:
        nn, samples, sampling, estimators = (field.split(",") for field in text.split("/"))
        if (
            not set(nn) <= {"mutual", "union"}
            or not set(sampling) <= set(SAMPLING_MODES)
            or not set(estimators) <= set(ESTIMATORS)
        ):
            raise ValueError(text)
        return back_end_grid([n == "mutual" for n in nn], [int(n) for n in samples], sampling, estimators)
    except ValueError as error:
        raise typer.BadParameter(f"bad grid {text!r}: want e.g. {DEFAULT_GRID}") from error


def _cell(value, scale: float = 1.0, digits: int = 2) -> str:
    return "-" if value is None else f"{value * scale:.{digits}f}"


def markdown_table(rows: list[dict]) -> str:
    head = (
        "| method | group | pairs | RR | RTE cm | RRE deg | RR +ICP | RTE cm +ICP | RRE deg +ICP | IR | FMR "
        "| median s one-shot | +ICP | median s encoded | +ICP |\n" + "|---" * 15 + "|\n"
    )
    return head + "".join(
        f"| {r['method']} | {r['group']} | {r['pairs']} | {_cell(r['recall_ransac'])} | {_cell(r['rte_ransac'], 100, 1)} "
        f"| {_cell(r['rre_ransac'])} | {_cell(r['recall_refined'])} | {_cell(r['rte_refined'], 100, 1)} "
        f"| {_cell(r['rre_refined'])} | {_cell(r['inlier_ratio'], 1, 3)} | {_cell(r['feature_match_recall'])} "
        f"| {_cell(r['time_oneshot'], 1, 3)} | {_cell(r['time_refined'], 1, 3)} | {_cell(r['time_encoded'], 1, 3)} "
        f"| {_cell(r['time_encoded_refined'], 1, 3)} |\n"
        for r in rows
    )


def sweep_table(rows: list[dict]) -> str:
    """Groups as columns (recall, pairs in the header), one line per setting; times over all pairs."""
    groups = sorted({r["group"] for r in rows}, key=group_order)
    pairs = {r["group"]: r["pairs"] for r in rows}
    settings = list(dict.fromkeys(r["setting"] for r in rows))
    cells = {(r["setting"], r["group"]): r for r in rows}
    head = (
        "| weights | NN | samples | sampling | estimator | "
        + " | ".join(f"RR {g.removeprefix('overlap ')} ({pairs[g]})" for g in groups)
        + " | IR 10-30 | median s back end | cached | one-shot |\n"
        + "|---" * (len(groups) + 9)
        + "|\n"
    )
    lines = []
    for setting in settings:
        recall = [_cell(cells[setting, g]["recall_ransac"]) if (setting, g) in cells else "-" for g in groups]
        low = cells.get((setting, "overlap 10-30"), {})
        total = cells[setting, "all"]
        lines.append(
            "| "
            + " | ".join(str(v) for v in setting)
            + " | "
            + " | ".join(recall)
            + f" | {_cell(low.get('inlier_ratio'), 1, 3)} | {_cell(total['time_backend'], 1, 3)} "
            f"| {_cell(total['time_encoded'], 1, 3)} | {_cell(total['time_oneshot'], 1, 3)} |\n"
        )
    return head + "".join(lines)


def run_line(cached_clouds: bool, deskew: bool, sequences: list[str], weights: str) -> str:
    return (
        f"Weights: {weights}. Clouds: {'cached voxelised' if cached_clouds else 'raw scans'}"
        f"{', deskewed' if deskew else ''} of sequences {' '.join(sequences)}."
    )


def markdown(rows, num_samples: int | None, clouds_line: str) -> str:
    defaults = RegistrationConfig()
    parts = [
        clouds_line,
        f"PREDATOR back end: the RegistrationConfig defaults ({'mutual' if defaults.mutual else 'union'} "
        f"nearest neighbours, {num_samples or defaults.num_samples} sampled points, {defaults.estimator}).",
        "RR: registration recall (RTE < 2 m, RRE < 5 deg); RTE/RRE: means over the successes; '+ICP': "
        "point-to-plane ICP from the robust estimate (ICP and GICP rows start from identity). IR: inlier "
        "ratio of the correspondences (0.6 m); FMR: share of pairs with IR > 5 %. Times are medians per "
        "pair; 'encoded': `register_encoded` with both clouds already encoded. 'overlap <20': the pairs "
        "of 'overlap 10-30' below 20 %.",
        markdown_table(rows),
    ]
    if not any(row["group"] == "loop" for row in rows):
        parts.append("No loop pairs: the pair lists of these sequences hold none (no revisit was mined).")
    return "\n\n".join(parts)


SWEEP_TEXT = (
    "Same network output per pair and checkpoint (each cloud encoded once), only the back end varies; "
    "no ICP. RR per group (pairs in brackets; 'loop'/'overlap' pools as in the table above, '<20' is "
    "the part of 10-30 below 20 % overlap). Times: medians over all pairs of the back end alone "
    "(sample, match descriptors, robust estimate), cached (+ network match = `register_encoded`) "
    "and one-shot (+ encoding both clouds = `register`), without ICP."
)


def command(
    weights: Annotated[Path, typer.Option(help="PREDATOR checkpoint (default: shipped)")] = DEFAULT_WEIGHTS,
    data_root: Annotated[Path, typer.Option(help="generated data root")] = Path("runs/data/synthetic_kitti"),
    sequences: Annotated[list[str], typer.Option(help="test sequences")] = ("07", "08", "09"),
    max_pairs_per_bucket: Annotated[
        int | None, typer.Option(help="at most N pairs per pool (each overlap bucket, KITTI 10 m, loops); default all")
    ] = None,
    pools: Annotated[
        list[str] | None,
        typer.Option(
            metavar="POOL",
            help="only these pools, e.g. kitti10m 'loop 10-30' 'overlap 30-60=15' (=N: at most N of it; default all)",
        ),
    ] = None,
    methods: Annotated[
        list[str], typer.Option(help=f"methods to run, of {', '.join(METHODS)} (none: only the sweep)")
    ] = tuple(METHODS),
    num_samples: Annotated[int | None, typer.Option(help="PREDATOR sampled points (default: the config's)")] = None,
    sweep: Annotated[bool, typer.Option("--sweep", help="also sweep the back end on cached network outputs")] = False,
    sweep_weights: Annotated[
        list[Path] | None, typer.Option(help="checkpoints to sweep, model-only or training state (default: --weights)")
    ] = None,
    sweep_grid: Annotated[
        list[str] | None,
        typer.Option(
            metavar="NN/SAMPLES/SAMPLING/EST",
            help="a grid of back ends, comma lists per field, e.g. 'mutual/1000,5000/prob_om/robin_gnc'; "
            f"repeat for several (default: the full grid {DEFAULT_GRID})",
        ),
    ] = None,
    cached_clouds: Annotated[
        bool,
        typer.Option(
            "--cached-clouds",
            help="use the cached voxelised clouds instead of raw scans (faster; timings exclude voxelising)",
        ),
    ] = False,
    deskew: Annotated[
        bool,
        typer.Option(
            "--deskew",
            help="deskew the scans of swept synthetic sequences (motion distortion) with the ground-truth motion of "
            "the step before, as the node deskews clouds with point times; the pairs stay those mined on the raw scans",
        ),
    ] = False,
    seed: Annotated[int, typer.Option(help="seeds pair subsampling, sampling and RANSAC")] = 0,
    threads: Annotated[int | None, typer.Option(help="torch threads (default: torch's)")] = None,
    out: Annotated[Path | None, typer.Option(help="write per-pair records and tables as JSON")] = None,
    write_markdown: Annotated[
        Path | None,
        typer.Option(help=f"replace the '{SECTION}' section (methods) and its '{SWEEP_SECTION}' (sweep) here"),
    ] = None,
    note: Annotated[str, typer.Option(help="text put at the top of the markdown section (e.g. 'smoke run')")] = "",
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress bars")] = False,
) -> int:
    argv = given_argv()
    methods = chosen(methods, METHODS, "--methods")
    grids = [grid_spec(text) for text in sweep_grid or [DEFAULT_GRID]]
    if not data_root.is_dir():
        sys.exit(f"error: data root {data_root} does not exist; {GENERATE_HINT}")
    uses_predator = "predator" in methods
    sweep_weights = (sweep_weights or [weights]) if sweep else []
    for checkpoint in ([weights] if uses_predator else []) + sweep_weights:
        if not checkpoint.is_file():
            sys.exit(
                f"error: PREDATOR weights {checkpoint} not found; train with predator-ros train "
                "--config config/train_cpu_lean.yaml and pass --weights runs/cpu_lean/best_model.pt, "
                "or run only classical --methods"
            )
    if threads:
        import torch

        torch.set_num_threads(threads)
    shown = [("'<the note above>'" if i and argv[i - 1] == "--note" else a) for i, a in enumerate(argv)]
    report = Report("benchmark registration", shown)
    try:
        pairs = select_pairs(data_root, sequences, max_pairs_per_bucket, seed, pools)
    except FileNotFoundError as error:
        sys.exit(f"error: {error}")
    model = None
    if uses_predator:
        from predator_ros.registration.predator import load_model

        model = load_model(weights)
    built = {name: build_method(name, model=model, num_samples=num_samples, seed=seed) for name in methods}
    try:
        clouds = Clouds(data_root, cached=cached_clouds, deskew=deskew)
    except ValueError as error:
        sys.exit(f"error: {error}")
    print(f"{len(pairs)} pairs from {' '.join(sequences)}; methods {' '.join(built)}", flush=True)
    records = run_methods(pairs, clouds, built, not no_progress)
    rows = summarize(records)
    if rows:
        print(markdown_table(rows))
    sweep_records = []
    if sweep:
        grid = list(dict.fromkeys(b for spec in grids for b in spec))
        models = {str(checkpoint): load_weights(checkpoint) for checkpoint in sweep_weights}
        sweep_records = run_sweep(pairs, clouds, models, grid, seed=seed, progress=not no_progress)
    sweep_rows = summarize_sweep(sweep_records) if sweep_records else []
    if sweep_rows:
        print(sweep_table(sweep_rows))
    result = {"command": argv, "machine": report.machine(), "started": report.started.isoformat(), "rows": rows}
    write_json(out, {**result, "sweep": sweep_rows, "records": records, "sweep_records": sweep_records})
    if write_markdown:
        if rows:
            clouds_line = run_line(cached_clouds, deskew, sequences, f"`{weights}`")
            text = report.section(markdown(rows, num_samples, clouds_line), intro=note)
            report.write(write_markdown, SECTION, text, "registration", result)
        if sweep_rows:
            clouds_line = run_line(cached_clouds, deskew, sequences, ", ".join(f"`{w}`" for w in sweep_weights))
            body = "\n\n".join([clouds_line, SWEEP_TEXT, sweep_table(sweep_rows)])
            report.write(write_markdown, SWEEP_SECTION, report.section(body, intro=note), parent=SECTION)
    return 0


main = tool(command, lists=("--sequences", "--pools", "--methods", "--sweep-weights"))


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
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
            link("Registration"),
        ),
        ("below 20 % overlap", recall(method, "overlap <20"), link("Registration")),
        (
            "30-60 % / > 60 % / KITTI 10 m",
            " / ".join(recall(method, group).split(" ")[0] for group in ("overlap 30-60", "overlap >60", "kitti10m")),
            link("Registration"),
        ),
    ]
