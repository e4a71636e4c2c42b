"""Training throughput: seconds per `Trainer.train_step` on the generated training data, per variant
(torch threads, frozen parts), each variant timed in turns with the others so that they share the
machine's load alike. Needs the data of the config's spec (predator-ros make-data).

    predator-ros benchmark training --config config/train_cpu_lean.yaml --steps 20 --rounds 3 \\
        --write-markdown docs/BENCHMARKS.md
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report
from predator_ros.tool import chosen, given_argv, tool

# name -> TrainConfig overrides
VARIANTS = {
    "threads 2": {"threads": 2},
    "threads 1": {"threads": 1},
    "threads 1, encoder frozen": {"threads": 1, "freeze": ["encoder"]},
}


def seconds_per_step(trainer, steps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        trainer.train_step()
    return (time.perf_counter() - start) / steps


def command(
    config: Annotated[str, typer.Option()] = "config/train_cpu_lean.yaml",
    variants: Annotated[list[str], typer.Option(help=f"of {', '.join(VARIANTS)}")] = tuple(VARIANTS),
    steps: Annotated[int, typer.Option(help="steps timed per variant and round")] = 20,
    rounds: Annotated[int, typer.Option(help="turns of all variants; the median is reported")] = 3,
    write_markdown: Annotated[Path | None, typer.Option(help="write the 'Training throughput' section here")] = None,
) -> int:
    import torch

    from predator_ros.training.config import TrainConfig
    from predator_ros.training.trainer import Trainer

    report = Report("benchmark training", given_argv())
    base = TrainConfig.from_yaml(config).to_dict()
    trainers = {}
    for name in chosen(variants, tuple(VARIANTS), "--variants"):
        cfg = TrainConfig.from_dict({**base, **VARIANTS[name], "validation": {"pairs": 0}, "run_dir": "runs/bench"})
        trainers[name] = Trainer(cfg, progress_bar=False)
        trainers[name].train_step()  # warm-up: first-use allocations
    times = {name: [] for name in trainers}
    loads = []
    for _ in range(rounds):
        for name, trainer in trainers.items():
            torch.set_num_threads(trainer.cfg.threads)  # process-wide: set for each variant's turn
            times[name].append(seconds_per_step(trainer, steps))
            loads.append(os.getloadavg()[0])
    lines = [
        f"Load average {min(loads):.1f}-{max(loads):.1f} while timing. Config `{config}`, {steps} steps x {rounds} "
        "rounds per variant, in turns.",
        "",
        "| variant | s/step (median of rounds) | steps/s | rounds |",
        "|---|---|---|---|",
    ]
    for name, seconds in times.items():
        median = float(np.median(seconds))
        lines.append(f"| {name} | {median:.2f} | {1 / median:.2f} | {', '.join(f'{v:.2f}' for v in seconds)} |")
    text = report.section("\n".join(lines))
    print(text)
    if write_markdown:
        report.write(write_markdown, "## Training throughput", text)
    return 0


main = tool(command, lists=("--variants",))
