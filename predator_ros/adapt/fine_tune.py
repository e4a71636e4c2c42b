"""`predator-ros adapt BAG [BAG ...] --out W.pt`: fine-tune PREDATOR on the user's own drives, without ground truth.

1. poses of each bag with the replay's odometry choice, and pseudo ground truth (pseudo_labels.py);
2. the pairs written as a temporary data set in the trainer's layout (scan caches, pair lists, a data spec), so
   the Trainer runs unchanged: the training stretches as its train split, the held-out stretches beside it, and
   the rehearsal drives of the shipped sensors (generated once) in the train split with their share of the draws;
3. held-out registration recall and overlap AUC per distance bin with the starting weights, fine-tuning from
   them for --minutes (or --steps), the same evaluation after;
4. the weights only when the held-out results got better, and a card (W.card.md, W.card.json) in any case.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predator_ros.adapt.config import AdaptConfig
from predator_ros.adapt.pseudo_labels import (
    AdaptError,
    Drive,
    OdometryOptions,
    PseudoLabels,
    check_motion,
    pseudo_label,
    read_drive,
)
from predator_ros.data.pair_io import load_pairs, save_pairs
from predator_ros.data.pair_mining import bucket_counts
from predator_ros.training.config import PAIR_ORIGINS
from predator_ros.training.data_spec import DataSpec, SequenceSpec, cache_dir, pairs_path

# The data spec's splits: what is trained on, what is held out, and the held-out candidates under the bag's
# ground truth (only when it has one: a check of the pseudo labels' verdict, never used to judge)
TRAIN, HELD_OUT, TRUTH = "train", "val", "test"
JUDGED_SPLITS = {"held_out": HELD_OUT, "held_out_ground_truth": TRUTH}  # card key: split


@dataclass
class AdaptResult:
    written: bool  # weights written to the output path
    verdict: str  # one line: better, no better, or cannot judge, and why
    card: dict  # what the card files hold


def card_paths(out: Path) -> tuple[Path, Path]:
    return out.with_name(out.stem + ".card.md"), out.with_name(out.stem + ".card.json")


def bin_labels(edges: list[float]) -> list[str]:
    return [f"{lo:g}-{hi:g} m" for lo, hi in zip(edges[:-1], edges[1:])]


def prepare_rehearsal(config: AdaptConfig, progress: bool) -> DataSpec | None:
    """The rehearsal drives generated, cached and mined as make-data does, once, under their folder (later runs
    reuse them; the raw scans are removed, the voxelised caches are what training reads); None when off."""
    from predator_ros.training.prepare import generated, prepare_sequence

    rehearsal = config.rehearsal
    if rehearsal.share == 0 or not rehearsal.drives:
        return None
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    folder = Path(rehearsal.folder or cache / "predator_ros" / "rehearsal").resolve()
    spec = DataSpec(
        root=str(folder),
        voxel_size=config.voxel_size,
        max_range=config.max_range,
        min_overlap=config.min_overlap,
        drive=rehearsal.pairs,
        splits={TRAIN: rehearsal.drives},
    )
    made_with = folder / "rehearsal_data.yaml"
    if made_with.is_file() and DataSpec.from_yaml(made_with) != spec:
        raise AdaptError(
            f"the rehearsal drives under {folder} were made with other settings ({made_with}); remove the folder "
            "or give rehearsal.folder another one"
        )
    folder.mkdir(parents=True, exist_ok=True)
    spec.to_yaml(made_with)
    for seq in rehearsal.drives:
        raw = folder / "sequences" / seq.sequence / "velodyne"
        if generated(folder, seq) and not raw.exists():
            continue  # made by an earlier run (generated() stops on other settings)
        print(f"rehearsal drive: {prepare_sequence(folder, spec, seq, progress)} under {folder}", flush=True)
        shutil.rmtree(raw)
    return spec


def rehearsal_pairs(rehearsal: DataSpec, sequence: str) -> list:
    """A rehearsal drive's pairs: make-data's mined ones and those along the drive, in one list."""
    return [pair for origin in PAIR_ORIGINS for pair in load_pairs(pairs_path(rehearsal.root, sequence, origin))]


def write_dataset(
    root: Path, drives: list[Drive], labels: list[PseudoLabels], config: AdaptConfig, rehearsal: DataSpec | None = None
) -> Path:
    """Scan caches and pair lists of every drive (and rehearsal drive) in the trainer's layout; the data spec's path."""
    splits: dict[str, list[SequenceSpec]] = {TRAIN: [], HELD_OUT: [], TRUTH: []}
    for seq in rehearsal.sequences(TRAIN) if rehearsal else []:
        folder = cache_dir(root, seq.sequence, config.voxel_size, config.max_range)
        folder.parent.mkdir(parents=True, exist_ok=True)
        folder.symlink_to(cache_dir(rehearsal.root, seq.sequence, config.voxel_size, config.max_range))
        save_pairs(pairs_path(root, seq.sequence), rehearsal_pairs(rehearsal, seq.sequence))
        splits[TRAIN].append(seq)
    for k, (drive, label) in enumerate(zip(drives, labels)):
        name = f"bag{k}"
        folder = cache_dir(root, name, config.voxel_size, config.max_range)
        folder.mkdir(parents=True)
        for i, scan in enumerate(drive.scans):
            np.save(folder / f"{i:06d}.npy", scan)
        save_pairs(pairs_path(root, name), label.train)
        splits[TRAIN].append(SequenceSpec(sequence=name, seed=k))
        for n, (split, suffix, pairs) in enumerate(
            [(HELD_OUT, "held", label.held_out), (TRUTH, "truth", label.held_out_truth)], start=1
        ):
            if pairs:
                cache_dir(root, f"{name}_{suffix}", config.voxel_size, config.max_range).symlink_to(folder)
                save_pairs(pairs_path(root, f"{name}_{suffix}"), pairs)
                splits[split].append(SequenceSpec(sequence=f"{name}_{suffix}", seed=n * len(drives) + k))
    spec = DataSpec(root=str(root), voxel_size=config.voxel_size, max_range=config.max_range, splits=splits)
    path = root / "adapt_data.yaml"
    spec.to_yaml(path)
    return path


def evaluation_bins(dataset, config: AdaptConfig) -> dict[str, list[int]]:
    """Held-out pair indices per distance bin, at most eval_pairs_per_bin each (a fixed random subset)."""
    rng = np.random.default_rng([config.seed, 5])
    distance = np.array([np.linalg.norm(ref.pair.T_target_source[:3, 3]) for ref in dataset.refs])
    bins = {}
    for label, lo, hi in zip(bin_labels(config.distance_bins), config.distance_bins[:-1], config.distance_bins[1:]):
        members = np.flatnonzero((distance >= lo) & (distance < hi))
        if len(members) > config.eval_pairs_per_bin:
            members = np.sort(rng.choice(members, config.eval_pairs_per_bin, replace=False))
        if len(members):
            bins[label] = members.tolist()
    return bins


def held_out_set(spec_path: Path, split: str, config: AdaptConfig) -> tuple | None:
    """(dataset, bins) of a held-out split, None when the drives give it no pairs in the distance bins."""
    from predator_ros.training.dataset import PairDataset

    spec = DataSpec.from_yaml(spec_path)
    if not spec.sequences(split):
        return None
    dataset = PairDataset(spec, split, spec_path.parent, ["mined"])
    bins = evaluation_bins(dataset, config)
    return (dataset, bins) if bins else None


def evaluate(model, dataset, bins: dict[str, list[int]], progress: bool) -> dict:
    """{bin: {pairs, recall, overlap_auc}} and 'all', through the trainer's validation (the shipped back end)."""
    from predator_ros.training.validation import validate

    table = {}
    for label, indices in bins.items():
        metrics = validate(model, dataset, indices, True, progress)
        table[label] = {
            "pairs": len(indices),
            "recall": metrics["registration_recall"],
            "overlap_auc": metrics["overlap_auc"],
        }
    pairs = sum(row["pairs"] for row in table.values())
    table["all"] = {
        key: float(sum(row[key] * row["pairs"] for row in table.values()) / pairs) for key in ("recall", "overlap_auc")
    } | {"pairs": pairs}
    return table


def judge(before: dict | None, after: dict | None, min_gain: float) -> tuple[bool, str]:
    """Better only when held-out recall did not fall and recall + overlap AUC rose by min_gain (the trainer's
    selection adds the two too)."""
    if not before:
        return False, "cannot judge: no held-out pairs (the drive is too short for a held-out stretch)"
    b, a = before["all"], after["all"]
    better = a["recall"] >= b["recall"] and a["recall"] + a["overlap_auc"] >= b["recall"] + b["overlap_auc"] + min_gain
    return better, (
        f"{'better' if better else 'no better'}: held-out recall {b['recall']:.3f} -> {a['recall']:.3f}, "
        f"overlap AUC {b['overlap_auc']:.3f} -> {a['overlap_auc']:.3f}"
    )


def truth_summary(errors: list[tuple[float, float]]) -> dict | None:
    """How far the kept pseudo labels are from the bag's ground truth, when it has one."""
    if not errors:
        return None
    rte, rre = np.array(errors).T
    return {
        "pairs": len(errors),
        "median_rte_m": float(np.median(rte)),
        "max_rte_m": float(rte.max()),
        "median_rre_deg": float(np.median(rre)),
        "max_rre_deg": float(rre.max()),
        "within_0.1m": float(np.mean(rte < 0.1)),
        "beyond_1m": float(np.mean(rte > 1.0)),  # wrong labels: a registration this far off counts as a failure
    }


def run_adapt(
    bags: list[str | Path],
    out: str | Path,
    weights: str | Path | None = None,
    minutes: float = 30.0,
    steps: int | None = None,
    options: OdometryOptions | None = None,
    config: AdaptConfig | None = None,
    progress: bool = True,
) -> AdaptResult:
    """The whole adapt run; AdaptError (one line) for a bag or setting it cannot use, with nothing written."""
    from predator_ros.model import CheckpointError, load_checkpoint, save_checkpoint
    from predator_ros.registration import DEFAULT_WEIGHTS
    from predator_ros.training.trainer import Trainer

    started = time.perf_counter()
    out, options, config = Path(out), options or OdometryOptions(), config or AdaptConfig()
    weights = Path(weights or DEFAULT_WEIGHTS)
    try:
        start_model, start_extra = load_checkpoint(weights)
    except CheckpointError as error:
        raise AdaptError(f"--weights: {error}") from None
    drives = []
    for bag in bags:
        drive = read_drive(bag, options, config, progress)
        check_motion(drive, config)
        drives.append(drive)
    labels = [pseudo_label(drive, config, progress) for drive in drives]
    dropped = sum((label.dropped for label in labels), Counter())
    if not any(label.train for label in labels):
        candidates = sum(label.candidates for label in labels)
        raise AdaptError(
            f"no trustworthy training pair: {candidates} candidates, {sum(label.straddling for label in labels)} "
            f"straddle a held-out stretch, dropped {dict(dropped) or 'none'}, "
            f"held out {sum(len(label.held_out) for label in labels)}"
        )
    pseudo = {
        "candidates": sum(label.candidates for label in labels),
        "straddling_held_out": sum(label.straddling for label in labels),
        "kept_train": sum(len(label.train) for label in labels),
        "kept_held_out": sum(len(label.held_out) for label in labels),
        "dropped": dict(dropped),
        "buckets": bucket_counts([p for label in labels for p in label.train + label.held_out]),
        "against_ground_truth": truth_summary([e for label in labels for e in label.truth_errors]),
    }
    print(
        f"pseudo ground truth: {pseudo['candidates']} candidate pairs, kept {pseudo['kept_train']} for training and "
        f"{pseudo['kept_held_out']} held out, dropped {pseudo['dropped']}, "
        f"{pseudo['straddling_held_out']} straddle a held-out stretch",
        flush=True,
    )
    rehearsal = prepare_rehearsal(config, progress) if steps != 0 and minutes > 0 else None  # nothing to train
    with tempfile.TemporaryDirectory(prefix="adapt_") as folder:
        root = Path(folder)
        spec_path = write_dataset(root, drives, labels, config, rehearsal)
        # what is judged on (the pseudo labels) and, when the bag has ground truth, its check against the truth
        held_sets = {key: held_out_set(spec_path, split, config) for key, split in JUDGED_SPLITS.items()}
        before = {key: evaluate(start_model, *held, progress) if held else None for key, held in held_sets.items()}
        train_config = config.train.replace(
            init_weights=str(weights),
            data_spec=str(spec_path),
            data_root=str(root),
            train_split=TRAIN,
            val_split=HELD_OUT,
            run_dir=str(root / "run"),
            export_path=str(root / "run" / "best_model.pt"),
            sequence_shares={
                seq.sequence: config.rehearsal.share / len(config.rehearsal.drives)
                for seq in (rehearsal.sequences(TRAIN) if rehearsal else [])
            },
        )
        handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        trainer = Trainer(train_config, device="cpu", progress_bar=progress)
        tick = time.perf_counter()
        try:
            trainer.fit(max_minutes=minutes, max_steps=steps)
        finally:
            for sig, handler in handlers.items():  # the trainer's stop-after-this-step handlers
                signal.signal(sig, handler)
        train_seconds = time.perf_counter() - tick
        trained_on = Counter(ref.sequence for ref in trainer.train_set.refs)  # pairs per sequence
        interpolate(trainer.model, start_model, config.interpolation)
        after = {key: evaluate(trainer.model, *held, progress) if held else None for key, held in held_sets.items()}
        better, verdict = judge(before["held_out"], after["held_out"], config.min_gain)
        card = {
            "weights": str(out),
            "written": better,
            "verdict": verdict,
            "started_from": str(weights),
            "bags": [
                {
                    "bag": str(bag),
                    "odometry": drive.odometry,
                    "scans_read": drive.scans_read,
                    "scans_kept": len(drive.scans),
                    "scans_dropped": dict(drive.dropped),
                    "length_m": drive.length_m,
                }
                for bag, drive in zip(bags, drives)
            ],
            "pseudo_ground_truth": pseudo,
            "rehearsal": {
                "share": config.rehearsal.share,
                "folder": rehearsal.root,
                "drives": {s.sequence: trained_on[s.sequence] for s in rehearsal.sequences(TRAIN)},
            }
            if rehearsal
            else None,
            "fine_tuning": {
                "steps": trainer.progress.step,
                "seconds": train_seconds,
                "seconds_per_step": train_seconds / max(1, trainer.progress.step),
                "minutes_budget": minutes,
                "steps_budget": steps,
            },
            **{key: {"before": before[key], "after": after[key]} for key in held_sets},
            "wall_time_s": time.perf_counter() - started,
            "config": config.to_dict(),
        }
        if better:
            out.parent.mkdir(parents=True, exist_ok=True)
            save_checkpoint(
                out,
                trainer.model,
                {
                    "adapted_from": str(weights),
                    "adapted_from_extra": {k: v for k, v in start_extra.items() if isinstance(v, (int, float, str))},
                    "bags": [str(bag) for bag in bags],
                    "steps": trainer.progress.step,
                    "held_out": {"before": before["held_out"]["all"], "after": after["held_out"]["all"]},
                },
            )
    write_card(out, card)
    return AdaptResult(better, verdict, card)


def interpolate(model, start_model, share: float) -> None:
    """In place: the model's weights `share` of the way from start_model's to its own (weight-space
    interpolation, as WiSE-FT does: most of the fine-tuning's gain, less of its loss elsewhere)."""
    import torch

    start = start_model.state_dict()
    with torch.no_grad():
        for name, tensor in model.state_dict().items():
            if tensor.is_floating_point():
                tensor.copy_(start[name] + share * (tensor - start[name]))


def write_card(out: Path, card: dict) -> None:
    md, js = card_paths(out)
    md.parent.mkdir(parents=True, exist_ok=True)
    js.write_text(json.dumps(card, indent=1, default=float))
    md.write_text(card_markdown(card))


def card_markdown(card: dict) -> str:
    pseudo, tuning = card["pseudo_ground_truth"], card["fine_tuning"]
    lines = [
        f"# Adapted PREDATOR weights: {Path(card['weights']).name}",
        "",
        f"**Verdict:** {card['verdict']}; weights {'written' if card['written'] else 'NOT written'}.",
        "",
        f"Started from `{card['started_from']}`; {tuning['steps']} fine-tuning steps in {tuning['seconds'] / 60:.1f} min "
        f"({tuning['seconds_per_step']:.1f} s per step); wall time {card['wall_time_s'] / 60:.1f} min.",
        "",
        "| bag | odometry | scans read / kept | driven (m) |",
        "|---|---|---|---|",
        *(
            f"| `{b['bag']}` | {b['odometry']['source']} | {b['scans_read']} / {b['scans_kept']} | {b['length_m']:.0f} |"
            for b in card["bags"]
        ),
        "",
        f"Pseudo ground truth: {pseudo['candidates']} candidate pairs, {pseudo['kept_train']} kept for training, "
        f"{pseudo['kept_held_out']} held out, {pseudo['straddling_held_out']} straddling a held-out stretch (unused), "
        f"dropped: {pseudo['dropped'] or 'none'}.",
    ]
    if card["rehearsal"]:
        drives = ", ".join(f"{name} ({pairs} pairs)" for name, pairs in card["rehearsal"]["drives"].items())
        lines += ["", f"Rehearsal: {card['rehearsal']['share']:.0%} of the fine-tuning's pairs from {drives}."]
    truth = pseudo["against_ground_truth"]
    if truth:
        lines += [
            "",
            f"Against the bag's ground truth ({truth['pairs']} kept pairs): median error {truth['median_rte_m']:.3f} m / "
            f"{truth['median_rre_deg']:.2f} deg, max {truth['max_rte_m']:.2f} m / {truth['max_rre_deg']:.2f} deg, "
            f"{truth['within_0.1m']:.0%} within 0.1 m, {truth['beyond_1m']:.1%} beyond 1 m.",
        ]
    tables = [
        ("held_out", "the pseudo ground truth"),
        ("held_out_ground_truth", "the bag's ground truth, all held-out candidates with enough overlap under it"),
    ]
    for key, against in tables:
        before, after = card[key]["before"], card[key]["after"]
        if before:
            lines += ["", *held_out_table(before, after, against)]
    return "\n".join(lines) + "\n"


def held_out_table(before: dict, after: dict, against: str) -> list[str]:
    return [
        "Held-out stretches (never trained on): registration recall (RTE < 2 m, RRE < 5 deg against "
        f"{against}, no ICP) and overlap AUC",
        "",
        "| distance | pairs | recall before | recall after | AUC before | AUC after |",
        "|---|---|---|---|---|---|",
        *(
            f"| {label} | {row['pairs']} | {row['recall']:.3f} | {after[label]['recall']:.3f} | "
            f"{row['overlap_auc']:.3f} | {after[label]['overlap_auc']:.3f} |"
            for label, row in before.items()
        ),
    ]
