"""A repetitive street seen in two different places must not close a loop (shipped weights, real Open3D).

Two worlds of the same generator style (a street grid: the same facades, kerbs and trees) are two
different places that look alike. Odometry claims they are the same place (identity prior), which is
what a badly drifted odometry says at a parallel street. ICP from that prior converges onto the ground
and facades (a fitness a fitness-only check would take); the overlap head's disagreement rejects it.
"""

import numpy as np
import pytest

from predator_ros.data.synthetic import plan_drive
from predator_ros.mapping.acceptance import Hypotheses, decide
from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.registration import DEFAULT_WEIGHTS, IcpPointToPlane, PredatorRegistration


@pytest.fixture(scope="module")
def two_streets():
    return plan_drive(777, 12, "grid", 32, 2.0, 0), plan_drive(778, 12, "grid", 32, 2.0, 0)


@pytest.mark.parametrize("scan", [0, 10])
def test_two_places_of_a_repetitive_street_are_rejected(two_streets, scan):
    assert DEFAULT_WEIGHTS.is_file(), f"the shipped weights are missing: {DEFAULT_WEIGHTS}"
    first, second = (drive.scan(scan)[:, :3] for drive in two_streets)
    prior = np.eye(4)  # odometry says: the same place
    hypotheses = Hypotheses(
        PredatorRegistration().register(first, second), IcpPointToPlane().register(first, second, prior)
    )
    config = AcceptanceConfig()
    assert hypotheses.from_prior.fitness > config.min_fitness  # ICP found something to fit

    decision = decide(hypotheses, prior, path_length=300.0, config=config)

    assert not decision.accepted, decision.reason
    assert "overlap_agreement" in decision.failed
