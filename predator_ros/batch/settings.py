"""What every task of a batch needs to know: the replay options of each bag and the verification method.

One frozen value, sent once to every task (Ray pickles it), so all bags are processed alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from predator_ros.evaluation import Drift
from predator_ros.mapping import MappingConfig


@dataclass(frozen=True)
class BatchSettings:
    method: str = "predator"  # verification (mapping/verifiers.py METHODS)
    config: MappingConfig = field(default_factory=MappingConfig)
    drift: Drift = Drift(0.02, 0.02)  # simulated odometry drift for bags with ground truth only, as replay_bag
    weights: str | None = None  # PREDATOR checkpoint (None: the shipped one)
    device: str = "cpu"
    # A later bag's keyframes query the earlier bags every `query_every` keyframes: consecutive keyframes
    # retrieve the same place, and the pipeline too searches once per loop.min_interval after a loop.
    query_every: int = 5

    def replay_args(self, bag: Path) -> SimpleNamespace:
        """The options `replay_bag BAG --fast` would run this bag with (topics and odometry found alike)."""
        from predator_ros.replay.command import parse_args

        args = parse_args([str(bag), "--method", self.method, "--device", self.device, "--no-plots", "--no-progress"])
        args.drift, args.weights = self.drift, self.weights
        return args
