"""Training throughput: seconds per `Trainer.train_step` on the generated training data, per variant
(torch threads, frozen parts), each variant timed in turns with the others so that they share the
machine's load alike. Needs the data of the config's spec (predator-ros make-data).

    predator-ros benchmark training --config config/train_cpu_lean.yaml --steps 20 --rounds 3 \\
        --write-markdown docs/BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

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


def main(argv: list[str] | None = None) -> int:
    import torch

    from predator_ros.training.config import TrainConfig
    from predator_ros.training.trainer import Trainer

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="config/train_cpu_lean.yaml")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--steps", type=int, default=20, help="steps timed per variant and round")
    parser.add_argument("--rounds", type=int, default=3, help="turns of all variants; the median is reported")
    parser.add_argument("--write-markdown", default=None, help="write the 'Training throughput' section here")
    args = parser.parse_args(argv)

    base = TrainConfig.from_yaml(args.config).to_dict()
    trainers = {}
    for name in args.variants:
        cfg = TrainConfig.from_dict({**base, **VARIANTS[name], "validation": {"pairs": 0}, "run_dir": "runs/bench"})
        trainers[name] = Trainer(cfg, progress_bar=False)
        trainers[name].train_step()  # warm-up: first-use allocations
    times = {name: [] for name in trainers}
    loads = []
    for _ in range(args.rounds):
        for name, trainer in trainers.items():
            torch.set_num_threads(trainer.cfg.threads)  # process-wide: set for each variant's turn
            times[name].append(seconds_per_step(trainer, args.steps))
            loads.append(os.getloadavg()[0])
    lines = [
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{min(loads):.1f}-{max(loads):.1f} while timing (other jobs ran). Config `{args.config}`, "
        f"{args.steps} steps x {args.rounds} rounds per variant, in turns.",
        "",
        f"Command: `predator-ros benchmark training --config {args.config} --steps {args.steps} "
        f"--rounds {args.rounds}`",
        "",
        "| variant | s/step (median of rounds) | steps/s | rounds |",
        "|---|---|---|---|",
    ]
    for name, values in times.items():
        median = float(np.median(values))
        lines.append(f"| {name} | {median:.2f} | {1 / median:.2f} | {', '.join(f'{v:.2f}' for v in values)} |")
    text = "\n".join(lines)
    print(text)
    if args.write_markdown:
        from predator_ros.benchmarks.results import write_section

        write_section(args.write_markdown, "## Training throughput", text)
    return 0
