"""Metrics as CSV (one file per kind, appended, header once) and a PNG of the training curves."""

from __future__ import annotations

import csv
from pathlib import Path


def append_row(path: Path, row: dict) -> None:
    new = not path.is_file()
    with path.open("a", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as stream:
        return [
            {k: float(v) if v not in ("", None) else float("nan") for k, v in row.items()}
            for row in csv.DictReader(stream)
        ]


def truncate_after(path: Path, step: int) -> None:
    """Drop rows logged after `step` (a resumed run repeats the steps since its checkpoint)."""
    if not path.is_file():
        return
    with path.open(newline="") as stream:
        reader = csv.DictReader(stream)
        fields, rows = reader.fieldnames, [r for r in reader if float(r["step"]) <= step]
    with path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def plot_curves(train_csv: Path, val_csv: Path, out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, val = read_rows(train_csv), read_rows(val_csv)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    if train:
        steps = [r["step"] for r in train]
        for key in ("total", "circle", "overlap", "matchability"):
            axes[0].plot(steps, [r[key] for r in train], label=key)
        axes[1].plot(steps, [r["matched"] for r in train], label="train matched fraction")
    if val:
        steps = [r["step"] for r in val]
        axes[0].plot(steps, [r["loss"] for r in val], "k--o", label="val total")
        for key in ("registration_recall", "feature_match_recall", "inlier_ratio", "matched"):
            axes[2].plot(steps, [r[key] for r in val], "-o", label=f"val {key}")
    axes[0].set_yscale("log")  # the circle loss is ~100x the BCE losses
    axes[0].set_title("losses (train: mean over log window)")
    axes[1].axhline(0.3, color="grey", linestyle=":", label="matchability switch")
    axes[1].set_title("fraction of sampled points matched")
    axes[2].set_title("validation")
    axes[2].set_ylim(0, 1)
    for ax in axes:
        ax.set_xlabel("step (pairs)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
