"""The training loop: sample a pair, augment, forward, PREDATOR losses, one optimiser step.

Batch size 1 pair (the paper). The learning rate is a pure function of the step (warm-up, then
x decay per epoch), so optimiser + step + progress restore the schedule exactly. The matchability
loss joins once the mean matched fraction of the last `switch_window` (20) steps reaches the switch (paper: 30 %).
Checkpoints: runs/<name>/last.pt every `checkpoint_minutes`, at each epoch end and on stop;
the best model by validation registration recall goes to `export_path` (model-only format).
The numpy half of a step (pair, augmentation, pyramids, kernel influences) runs on a thread one step
ahead, so it overlaps the torch half on the other core; modules named in `freeze` are not trained.
`l2_sp` > 0 adds the L2-SP penalty (distance to the starting weights) to the loss: fine-tuning stays near its start.
"""

from __future__ import annotations

import math
import signal
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from predator_ros.model import (
    EncoderInputs,
    PredatorLoss,
    PredatorModel,
    calibrate_neighbor_limits,
    load_checkpoint,
    save_checkpoint,
    with_neighbor_limits,
)
from predator_ros.training.config import TrainConfig
from predator_ros.training.curves import append_row, plot_curves, truncate_after
from predator_ros.training.data_spec import DataSpec
from predator_ros.training.dataset import PairDataset, Sample, fixed_subset, step_rng
from predator_ros.training.state import Progress, load_state, save_state
from predator_ros.training.validation import validate


@dataclass
class PreparedStep:
    """The numpy half of one training step, made ahead of it."""

    step: int
    sample: Sample
    source: EncoderInputs
    target: EncoderInputs


def pick_device(name: str | None) -> torch.device:
    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_optimizer(model: PredatorModel, cfg) -> torch.optim.Optimizer:
    """The optimiser of every parameter; frozen ones have no gradient, so it leaves them as they are."""
    if cfg.optimizer.name == "adam":
        return torch.optim.Adam(
            model.parameters(),
            lr=cfg.optimizer.learning_rate,
            betas=(min(cfg.optimizer.momentum, 0.999), 0.999),
            weight_decay=cfg.optimizer.weight_decay,
        )
    return torch.optim.SGD(
        model.parameters(),
        lr=cfg.optimizer.learning_rate,
        momentum=cfg.optimizer.momentum,
        weight_decay=cfg.optimizer.weight_decay,
    )


def learning_rate(cfg: TrainConfig, step: int) -> float:
    o = cfg.optimizer
    warm = min(1.0, (step + 1) / o.warmup_steps) if o.warmup_steps > 0 else 1.0
    return o.learning_rate * warm * o.lr_decay_per_epoch ** (step // cfg.pairs_per_epoch)


class Trainer:
    def __init__(self, cfg: TrainConfig, device=None, resume: str | Path | None = None, progress_bar: bool = True):
        self.cfg, self.device, self.progress_bar = cfg, pick_device(device), progress_bar
        if self.device.type == "cpu" and cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        spec = DataSpec.from_yaml(cfg.data_spec)
        self.train_set = PairDataset(spec, cfg.train_split, cfg.data_root, cfg.pair_origins)
        val = cfg.validation
        self.val_set = PairDataset(spec, cfg.val_split, cfg.data_root, val.pair_origins) if val.pairs else None
        self.val_indices = fixed_subset(self.val_set, cfg.validation.pairs, cfg.seed) if self.val_set else []
        self.weights = self.train_set.weights(cfg.bucket_weights, cfg.sequence_shares)
        self.run_dir = Path(cfg.run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if resume:
            self.model, optimizer_state, self.progress, saved_config = load_state(resume, self.device)
            changed = sorted(k for k, v in cfg.to_dict().items() if saved_config.get(k) != v)
            if changed:  # e.g. pairs_per_epoch changes the lr schedule: say so, the YAML wins
                print(f"warning: resuming with changed settings {changed} (the given config is used)", flush=True)
            self.optimizer = make_optimizer(self.model, cfg)
            self.optimizer.load_state_dict(optimizer_state)
            for name in ("train.csv", "val.csv"):
                truncate_after(self.run_dir / name, self.progress.step)
        elif cfg.init_weights:
            start, _ = load_checkpoint(cfg.init_weights)
            self.model = PredatorModel(cfg.network_config(start.cfg)).to(self.device)
            self.model.load_state_dict(start.state_dict())
            self.optimizer = make_optimizer(self.model, cfg)
            self.progress = Progress()
        else:
            self.model = PredatorModel(self._calibrated_config()).to(self.device)
            self.optimizer = make_optimizer(self.model, cfg)
            self.progress = Progress()
        self._restart_selection_if_validation_changed()
        for name in cfg.freeze:
            getattr(self.model, name).requires_grad_(False)
        if self.model.cfg.loss.matchability_switch < 0 and not self.progress.matchability_enabled:
            self.progress.matchability_enabled, self.progress.matchability_step = True, self.progress.step
        self.loss_fn = PredatorLoss(self.model.cfg.loss, self.progress.matchability_enabled)
        self.start_weights = self._start_weights() if cfg.l2_sp > 0 else {}
        self._stop_signal = False
        self._ahead = ThreadPoolExecutor(1, thread_name_prefix="prepare")
        self._next: Future | None = None

    def _restart_selection_if_validation_changed(self) -> None:
        """A best recall measured on other validation pairs (a widened val split) cannot be compared: start over."""
        pairs = [
            f"{r.sequence}:{r.pair.source}:{r.pair.target}" for r in (self.val_set.refs[i] for i in self.val_indices)
        ]
        p = self.progress
        if p.validation_pairs != pairs and p.best_step >= 0:
            print(
                f"warning: the validation pairs changed since the best model (step {p.best_step}); "
                "model selection starts over on the new pairs",
                flush=True,
            )
            p.best_metric, p.best_auc, p.best_step = float("-inf"), float("-inf"), -1
        p.validation_pairs = pairs

    def _start_weights(self) -> dict[str, torch.Tensor]:
        """w0 of the L2-SP penalty: init_weights' trained parameters (read again on resume, where the model is not)."""
        if not self.cfg.init_weights:
            raise ValueError("l2_sp > 0 keeps the weights near init_weights: set init_weights")
        start, _ = load_checkpoint(self.cfg.init_weights)
        state = start.state_dict()
        return {
            name: state[name].detach().to(self.device)
            for name, parameter in self.model.named_parameters()
            if parameter.requires_grad
        }

    def l2_sp_penalty(self) -> torch.Tensor:
        parameters = dict(self.model.named_parameters())
        return self.cfg.l2_sp * sum(((parameters[name] - w0) ** 2).sum() for name, w0 in self.start_weights.items())

    def _calibrated_config(self):
        """Fresh run: neighbour limits from evenly spread training scans, frozen into the config."""
        model_cfg = self.cfg.network_config()
        if self.cfg.calibrate_scans <= 0:
            return model_cfg
        refs = self.train_set.refs
        picks = np.linspace(0, len(refs) - 1, self.cfg.calibrate_scans).astype(int)
        clouds = [self.train_set.scan(refs[i].sequence, refs[i].pair.source) for i in picks]
        limits = calibrate_neighbor_limits(clouds, model_cfg)
        print(
            f"neighbour limits calibrated on {len(clouds)} training scans: {limits} "
            f"(preset {model_cfg.neighbor_limits})",
            flush=True,
        )
        return with_neighbor_limits(model_cfg, limits)

    # -- one step -------------------------------------------------------------------------------
    def prepare_step(self, step: int) -> PreparedStep:
        """Pair, augmentation, pyramids and influences of a step: a function of (seed, step) only."""
        rng = step_rng(self.cfg.seed, step)
        sample = self.train_set.sample(int(rng.choice(len(self.train_set), p=self.weights)), self.cfg.augment, rng)
        return PreparedStep(step, sample, self.model.prepare(sample.source), self.model.prepare(sample.target))

    def _prepared(self, step: int) -> PreparedStep:
        """This step's numpy half (made ahead if the last step asked for it); the next one starts now."""
        ahead = self._next.result() if self._next is not None else None
        prepared = ahead if ahead is not None and ahead.step == step else self.prepare_step(step)
        self._next = self._ahead.submit(self.prepare_step, step + 1)
        return prepared

    def train_step(self) -> dict:
        cfg, step = self.cfg, self.progress.step
        prepared = self._prepared(step)
        sample = prepared.sample
        self.loss_fn.rng = step_rng(cfg.seed, step, 1)
        self.loss_fn.matchability_enabled = self.progress.matchability_enabled
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(cfg, step)
        self.optimizer.zero_grad(set_to_none=True)
        output = self.model.match(self.model.encode(prepared.source), self.model.encode(prepared.target))
        losses = self.loss_fn(output, sample.T_target_source)
        l2_sp = self.l2_sp_penalty() if self.start_weights else torch.zeros(())
        total = losses["total"] + l2_sp
        finite = bool(torch.isfinite(total))
        grad_norm = float("nan")
        if finite:
            total.backward()
            clip = cfg.optimizer.grad_clip if cfg.optimizer.grad_clip > 0 else float("inf")
            grad_norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(), clip))
            if math.isfinite(grad_norm):
                self.optimizer.step()
        self._update_switch(losses["matched_fraction"])
        self.progress.step += 1
        penalty = {"l2_sp": l2_sp.item()} if self.start_weights else {}  # old runs' CSV columns stay as they were
        return {
            "total": total.item(),
            "circle": losses["circle"].item(),
            "overlap": losses["overlap"].item(),
            "matchability": losses["matchability"].item(),
            "matched": losses["matched_fraction"],
            "grad_norm": grad_norm,
            "points": len(sample.source) + len(sample.target),
            "skipped": float(not finite or not math.isfinite(grad_norm)),
            **penalty,
        }

    def _update_switch(self, matched: float) -> None:
        p = self.progress
        window = self.cfg.switch_window
        p.matched_history = (p.matched_history + [float(matched)])[-window:]
        if (
            not p.matchability_enabled
            and len(p.matched_history) == window
            and np.mean(p.matched_history) >= self.model.cfg.loss.matchability_switch
        ):
            p.matchability_enabled, p.matchability_step = True, p.step
            print(
                f"\nstep {p.step}: matched fraction {np.mean(p.matched_history):.2f} >= "
                f"{self.model.cfg.loss.matchability_switch}: matchability loss switched on",
                flush=True,
            )

    # -- bookkeeping ----------------------------------------------------------------------------
    def save(self) -> Path:
        path = self.run_dir / "last.pt"
        save_state(path, self.model, self.optimizer, self.progress, self.cfg.to_dict())
        return path

    def run_validation(self) -> dict | None:
        if not self.val_indices:
            return None
        start = time.perf_counter()
        metrics = validate(
            self.model, self.val_set, self.val_indices, self.progress.matchability_enabled, self.progress_bar
        )
        p = self.progress
        p.train_seconds += time.perf_counter() - start
        p.last_validation_seconds = p.train_seconds
        row = {"step": p.step, "epoch": p.epoch, "train_hours": p.train_seconds / 3600, **metrics}
        append_row(self.run_dir / "val.csv", row)
        # Both targets at once: a point of overlap AUC is worth a point of recall (48 pairs: steps of 2 %).
        better = metrics["registration_recall"] + metrics["overlap_auc"] > p.best_metric + p.best_auc
        if better:
            p.best_metric, p.best_auc, p.best_step = metrics["registration_recall"], metrics["overlap_auc"], p.step
            export = Path(self.cfg.export_path)
            export.parent.mkdir(parents=True, exist_ok=True)
            save_checkpoint(
                export,
                self.model,
                {
                    "step": p.step,
                    "epoch": p.epoch,
                    "train_hours": p.train_seconds / 3600,
                    "validation": {k: float(v) for k, v in metrics.items()},
                    "run": self.cfg.name,
                },
            )
        print(
            f"\nvalidation at step {p.step}: recall {metrics['registration_recall']:.3f} "
            f"FMR {metrics['feature_match_recall']:.3f} IR {metrics['inlier_ratio']:.3f} loss {metrics['loss']:.3f} "
            f"overlap AUC {metrics['overlap_auc']:.3f} r {metrics['overlap_correlation']:.2f}"
            f"{' (best, exported)' if better else ''}",
            flush=True,
        )
        self._plot()
        return metrics

    def _plot(self) -> None:
        try:
            plot_curves(self.run_dir / "train.csv", self.run_dir / "val.csv", self.run_dir / "curves.png")
        except Exception as error:  # a plot must never stop training
            print(f"warning: plotting failed: {error}", flush=True)

    def _on_signal(self, signum, frame) -> None:
        self._stop_signal = True

    # -- the loop -------------------------------------------------------------------------------
    def fit(self, max_minutes: float | None = None, max_steps: int | None = None) -> Progress:
        """Train until cfg.epochs, max_minutes of wall time or max_steps more steps; always checkpoints."""
        cfg, p = self.cfg, self.progress
        total_steps = cfg.epochs * cfg.pairs_per_epoch
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)
        start = last_save = time.perf_counter()
        stop_at = start + max_minutes * 60 if max_minutes else float("inf")
        last_step = p.step + max_steps if max_steps is not None else total_steps
        window: list[dict] = []
        if p.step == 0 and self.cfg.init_weights:  # the starting weights are the mark to beat
            self.run_validation()
        self.model.train()
        bar = tqdm(
            total=total_steps,
            initial=p.step,
            desc=f"train {cfg.name}",
            unit="pair",
            mininterval=30,
            disable=None if self.progress_bar else True,
        )
        try:
            while p.step < min(total_steps, last_step) and time.perf_counter() < stop_at and not self._stop_signal:
                tick = time.perf_counter()
                result = self.train_step()
                result["seconds"] = time.perf_counter() - tick
                p.train_seconds += result["seconds"]
                window.append(result)
                bar.update(1)
                if len(window) >= cfg.log_every:
                    self._log(window)
                    bar.set_postfix(
                        loss=f"{np.mean([w['total'] for w in window]):.3f}",
                        matched=f"{np.mean([w['matched'] for w in window]):.2f}",
                    )
                    window = []
                if p.step % cfg.pairs_per_epoch == 0:
                    p.epoch = p.step // cfg.pairs_per_epoch
                    self.run_validation()
                    self.save()
                    last_save = time.perf_counter()
                    continue
                minutes = cfg.validation.every_minutes
                if minutes > 0 and p.train_seconds - p.last_validation_seconds > minutes * 60:
                    self.run_validation()
                if time.perf_counter() - last_save > cfg.checkpoint_minutes * 60:
                    self.save()
                    last_save = time.perf_counter()
        finally:
            bar.close()
            if window:
                self._log(window)
            path = self.save()
            self._plot()
            print(
                f"checkpoint {path} at step {p.step} (epoch {p.epoch}, {p.train_seconds / 3600:.2f} h trained)",
                flush=True,
            )
        return p

    def _log(self, window: list[dict]) -> None:
        p = self.progress
        row = {
            "step": p.step,
            "epoch": p.step / self.cfg.pairs_per_epoch,
            "lr": learning_rate(self.cfg, p.step - 1),
            "train_hours": p.train_seconds / 3600,
            "matchability_on": int(p.matchability_enabled),
            **{k: float(np.mean([w[k] for w in window])) for k in window[0]},
        }
        append_row(self.run_dir / "train.csv", row)
