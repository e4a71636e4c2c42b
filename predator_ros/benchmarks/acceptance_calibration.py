"""Calibrate the loop-acceptance thresholds on held-out pairs, hard negatives included.

Data (this repository's generator, held-out test sequences: unseen style, unseen sensor):
  positives       revisit and drive pairs of every overlap bucket (registration_benchmark.select_pairs);
  hard negatives  keyframes of one drive 20-80 m apart whose clouds do not overlap (< 2 %: the next
                  street, the other side of a block), and pairs across two different worlds (the same
                  generator's repetitive facades, kerbs and trees, never the same place).
Each pair is verified as the node verifies a candidate: PREDATOR with the shipped weights and the
default back end (prior-free), and ICP from a prior (from-prior), once from a good prior (odometry
right to 0.3 m / 1 deg) and once from a bad one (3-15 m, 5-25 deg off, as after a long drift).
Every hypothesis is judged with all thresholds at zero to collect its signals, then the grid of
thresholds is searched for the highest recall at the target precision (1.0: no false loop).
A loop counts as correct by the KITTI criteria (RTE < 2 m, RRE < 5 deg).

  predator-ros calibrate-acceptance --write-markdown docs/BENCHMARKS.md
Needs the test split: predator-ros make-data --spec config/training_data.yaml --splits test
The collection, the scoring and the grid search: predator_ros/evaluation/acceptance.py.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, link
from predator_ros.evaluation.acceptance import (
    GRID,
    RECALL_SLACK,
    RECORDS,
    calibrate,
    collect,
    load_records,
    score,
)
from predator_ros.evaluation.summary import jsonable
from predator_ros.mapping.acceptance import FROM_PRIOR, PRIOR_FREE
from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.tool import given_argv, tool


def markdown(records: list[dict], chosen, plot: Path | None) -> str:
    scores = score(records, chosen)
    groups = sorted({(r["kind"], r["group"]) for r in records})
    lines = [
        "`--records runs/acceptance_calibration.json` re-scores the stored signals without registering again; "
        "timings are not part of this.",
        "",
        f"{sum(r['hypothesis'] == PRIOR_FREE for r in records)} pairs: "
        + ", ".join(
            f"{sum(1 for r in records if (r['kind'], r['group']) == g and r['hypothesis'] == PRIOR_FREE)}"
            f" {g[0]} ({g[1]})"
            for g in groups
        )
        + ". Each is verified prior-free (PREDATOR) and from a good and a bad prior (ICP).",
        "",
        f"Chosen thresholds (no false acceptance; within {RECALL_SLACK:.0%} of the most correct loops, the "
        "strictest, for a margin to the negatives): "
        + ", ".join(f"`{name}` {getattr(chosen, name)}" for name in GRID)
        + ".",
        "",
        "| hypothesis | pairs | correctly registered | accepted | correct | false | precision | recall |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in (PRIOR_FREE, FROM_PRIOR):
        s = scores[name]
        lines.append(
            f"| {name} | {s['pairs']} | {s['registered']} | {s['accepted']} | {s['correct']} | {s['false']} "
            f"| {s['precision']:.2f} | {s['recall']:.2f} |"
        )
    prior = [r for r in records if r["hypothesis"] == FROM_PRIOR and r["kind"] == "positive"]
    for label in ("good prior", "bad prior"):
        mine = [r for r in prior if r["prior"] == label]
        lines.append(
            f"\nICP from a {label}: {sum(r['correct'] for r in mine)} of {len(mine)} positives registered correctly."
        )
    if plot is not None:
        lines += ["", f"![precision/recall over the threshold grid]({plot.as_posix().removeprefix('docs/')})"]
    return "\n".join(lines) + "\n"


def plot_curve(path: Path, curve: list[dict], chosen) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6, 4.5))
    for name, marker in ((PRIOR_FREE, "o"), (FROM_PRIOR, "s")):
        recall = [c[f"{name}_recall"] for c in curve]
        precision = [c[f"{name}_precision"] for c in curve]
        axes.scatter(recall, precision, s=12, marker=marker, alpha=0.5, label=f"{name} (grid points)")
        best = next(c for c in curve if all(c[k] == getattr(chosen, k) for k in GRID))
        axes.scatter(
            [best[f"{name}_recall"]],
            [best[f"{name}_precision"]],
            s=120,
            marker="*",
            edgecolor="k",
            label=f"{name}: chosen",
        )
    axes.set(
        xlabel="recall (correct estimates accepted)",
        ylabel="precision",
        ylim=(0, 1.05),
        title="Loop acceptance thresholds on held-out pairs",
    )
    axes.legend(fontsize=8, loc="lower left")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    return path


def command(
    root: Annotated[Path, typer.Option()] = Path("runs/data/synthetic_kitti"),
    sequences: Annotated[list[str], typer.Option()] = ("07", "08", "09"),
    pairs_per_pool: Annotated[int, typer.Option(help="positives drawn per overlap/loop pool")] = 8,
    negatives: Annotated[int, typer.Option()] = 60,
    seed: Annotated[int, typer.Option()] = 0,
    weights: Annotated[Path | None, typer.Option()] = None,
    out: Annotated[Path, typer.Option()] = Path("runs/acceptance_calibration.json"),
    records: Annotated[Path | None, typer.Option(help="reuse the records of an earlier --out")] = None,
    write_markdown: Annotated[Path | None, typer.Option()] = None,
    plot: Annotated[Path, typer.Option()] = Path("docs/img/acceptance_pr.png"),
    records_out: Annotated[
        Path,
        typer.Option(help="with --write-markdown: the signals, for tests/test_evaluation_acceptance.py"),
    ] = RECORDS,
) -> int:
    # The records' own command: --records only re-scores them.
    argv = given_argv()
    kept = [o for i, o in enumerate(argv) if o != "--records" and (i == 0 or argv[i - 1] != "--records")]
    report = Report("calibrate-acceptance", kept)
    signals = (
        load_records(records)
        if records is not None
        else collect(root, sequences, pairs_per_pool, negatives, seed, weights)
    )
    chosen, curve = calibrate(signals)
    result = {"chosen": {k: getattr(chosen, k) for k in GRID}, "scores": score(signals, chosen)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(jsonable({"records": signals, **result, "curve": curve}), indent=1))
    print(json.dumps(jsonable(result), indent=1))
    if write_markdown is not None:
        text = report.section(markdown(signals, chosen, plot_curve(plot, curve, chosen)))
        report.write(write_markdown, "## Acceptance", text)
        records_out.parent.mkdir(parents=True, exist_ok=True)
        records_out.write_text(json.dumps(jsonable({"records": signals}), separators=(",", ":")) + "\n")
    return 0


main = tool(command, lists=("--sequences",))


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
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
            link("Acceptance"),
        )
    ]
