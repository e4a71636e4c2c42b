"""Train PREDATOR on the prepared synthetic KITTI data (make_training_data.py first).

Examples:
    predator-ros train --config config/train_cpu_lean.yaml
    predator-ros train --config config/train_cpu_lean.yaml --resume runs/cpu_lean/last.pt
    predator-ros train --config config/train_cpu_lean.yaml --max-minutes 60 --device cuda
The run stops cleanly (checkpoint written) at --max-minutes, at the configured epochs, or on SIGTERM/Ctrl-C.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.tool import tool
from predator_ros.training.config import TrainConfig
from predator_ros.training.trainer import Trainer


def command(
    config: Annotated[Path, typer.Option(help="training YAML (config/train_cpu_lean.yaml)")],
    resume: Annotated[Path | None, typer.Option(help="continue from a training checkpoint (last.pt)")] = None,
    max_minutes: Annotated[float | None, typer.Option(help="stop with a checkpoint after this wall time")] = None,
    max_steps: Annotated[int | None, typer.Option(help="stop after this many more steps")] = None,
    device: Annotated[str, typer.Option(help="'auto' (cuda if available), 'cpu', 'cuda', 'cuda:1' ...")] = "auto",
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no tqdm bar")] = False,
) -> int:
    try:
        cfg = TrainConfig.from_yaml(config)
        trainer = Trainer(cfg, device=device, resume=resume, progress_bar=not no_progress)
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
    trainer.fit(max_minutes=max_minutes, max_steps=max_steps)
    return 0


main = tool(command)
