"""Calibrate the loop-acceptance thresholds on held-out pairs with hard negatives (precision 1.0).

Example (the command behind docs/BENCHMARKS.md, section Acceptance):
  predator-ros calibrate-acceptance --write-markdown docs/BENCHMARKS.md
Needs the test split: predator-ros make-data --spec config/training_data.yaml --splits test
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

from predator_ros.benchmarks.acceptance_calibration import (
    GRID,
    RECALL_SLACK,
    RECORDS,
    calibrate,
    collect,
    load_records,
    score,
)
from predator_ros.benchmarks.results import write_section
from predator_ros.evaluation.summary import jsonable
from predator_ros.mapping.acceptance import FROM_PRIOR, PRIOR_FREE


def markdown(command: str, records: list[dict], chosen, curve: list[dict], plot: Path | None) -> str:
    scores = score(records, chosen)
    groups = sorted({(r["kind"], r["group"]) for r in records})
    lines = [
        f"Command: `{command}` (`--records runs/acceptance_calibration.json` re-scores the stored signals "
        "without registering again)",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, shared (timings are not part of this).",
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("runs/data/synthetic_kitti"))
    parser.add_argument("--sequences", nargs="+", default=["07", "08", "09"])
    parser.add_argument("--pairs-per-pool", type=int, default=8, help="positives drawn per overlap/loop pool")
    parser.add_argument("--negatives", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--weights", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path("runs/acceptance_calibration.json"))
    parser.add_argument("--records", type=Path, default=None, help="reuse the records of an earlier --out")
    parser.add_argument("--write-markdown", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=Path("docs/img/acceptance_pr.png"))
    parser.add_argument(
        "--records-out",
        type=Path,
        default=RECORDS,
        help="with --write-markdown: the signals, for tests/test_evaluation_acceptance_calibration.py",
    )
    args = parser.parse_args(argv)
    if args.records is not None:
        records = load_records(args.records)
    else:
        records = collect(args.root, args.sequences, args.pairs_per_pool, args.negatives, args.seed, args.weights)
    chosen, curve = calibrate(records)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            jsonable(
                {
                    "records": records,
                    "chosen": {k: getattr(chosen, k) for k in GRID},
                    "scores": score(records, chosen),
                    "curve": curve,
                }
            ),
            indent=1,
        )
    )
    print(
        json.dumps(
            jsonable({"chosen": {k: getattr(chosen, k) for k in GRID}, "scores": score(records, chosen)}), indent=1
        )
    )
    if args.write_markdown is not None:
        plot = plot_curve(args.plot, curve, chosen)
        # The records' own command: --records only re-scores them.
        options = sys.argv[1:] if argv is None else argv
        kept = [o for i, o in enumerate(options) if o != "--records" and (i == 0 or options[i - 1] != "--records")]
        command = "predator-ros calibrate-acceptance " + " ".join(kept)
        body = markdown(command.strip(), records, chosen, curve, plot)
        write_section(args.write_markdown, "## Acceptance", body)
        args.records_out.parent.mkdir(parents=True, exist_ok=True)
        args.records_out.write_text(json.dumps(jsonable({"records": records}), separators=(",", ":")) + "\n")
    return 0
