"""Train PREDATOR on the prepared synthetic KITTI data (make_training_data.py first).

Examples:
    predator-ros train --config config/train_cpu_lean.yaml
    predator-ros train --config config/train_cpu_lean.yaml --resume runs/cpu_lean/last.pt
    predator-ros train --config config/train_cpu_lean.yaml --max-minutes 60 --device cuda
The run stops cleanly (checkpoint written) at --max-minutes, at the configured epochs, or on SIGTERM/Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from predator_ros.training.config import TrainConfig
from predator_ros.training.trainer import Trainer


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, required=True, help="training YAML (config/train_cpu_lean.yaml)")
    parser.add_argument("--resume", type=Path, default=None, help="continue from a training checkpoint (last.pt)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop with a checkpoint after this wall time")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many more steps")
    parser.add_argument("--device", default="auto", help="'auto' (cuda if available), 'cpu', 'cuda', 'cuda:1' ...")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    args = parser.parse_args(argv)
    try:
        cfg = TrainConfig.from_yaml(args.config)
        trainer = Trainer(cfg, device=args.device, resume=args.resume, progress_bar=not args.no_progress)
    except (OSError, ValueError, TypeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    p = trainer.progress
    print(
        f"run {cfg.name} on {trainer.device}: {len(trainer.train_set)} train pairs, {len(trainer.val_indices)} val pairs, "
        f"{trainer.model.num_parameters() / 1e6:.2f} M parameters, starting at step {p.step} (epoch {p.epoch}), "
        f"matchability {'on' if p.matchability_enabled else 'off'}",
        flush=True,
    )
    trainer.fit(max_minutes=args.max_minutes, max_steps=args.max_steps)
    return 0
