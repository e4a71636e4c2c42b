"""The shipped PREDATOR weights register generated low-overlap revisits (issue 5).

The drive (seed 4242, suburb, 32 beams) is of a seed no training or validation sequence uses; its
revisits are driven in the opposite direction, so the two scans see the street from both sides.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from predator_ros.data.pairs import mutual_overlap
from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.metrics import overlap_score_quality, registration_success
from predator_ros.geometry.transforms import invert, transform_points
from predator_ros.registration import DEFAULT_WEIGHTS, PredatorRegistration

# (source scan, target scan) of revisits with 30-60 % overlap in both directions.
REVISITS = [(19, 99), (10, 110)]
# Per-point overlap AUC of the shipped weights on these pairs, less a margin (docs/MODEL_CARD.md).
OVERLAP_AUC_FLOOR = 0.7


@pytest.fixture(scope="module")
def drive():
    return plan_drive(4242, 200, "suburb", 32, 1.5, 1)


@pytest.fixture(scope="module")
def registrar():
    assert DEFAULT_WEIGHTS.is_file(), f"the shipped weights are missing: {DEFAULT_WEIGHTS}"
    return PredatorRegistration()


@pytest.mark.parametrize("source_id,target_id", REVISITS)
def test_shipped_weights_register_a_low_overlap_revisit(drive, registrar, source_id, target_id):
    T_target_source = invert(drive.poses_world[target_id]) @ drive.poses_world[source_id]
    source, target = drive.scan(source_id)[:, :3], drive.scan(target_id)[:, :3]
    overlap = mutual_overlap(source, target, T_target_source)
    yaw = np.degrees(np.arctan2(T_target_source[1, 0], T_target_source[0, 0]))
    assert 0.3 <= min(overlap) and max(overlap) <= 0.6 and abs(yaw) > 150  # low overlap, opposite direction

    result = registrar.register(source, target)

    assert registration_success(result.T_target_source, T_target_source), result
    assert result.num_inliers >= 30 and result.fitness > 0.3
    # the overlap head tells the shared part from the rest: higher on the true overlap
    truly_overlapping = _within(result.source_points, T_target_source, result.target_points, 0.45)
    assert result.source_overlap[truly_overlapping].mean() > result.source_overlap[~truly_overlapping].mean()
    quality = overlap_score_quality(
        result.source_points,
        result.target_points,
        T_target_source,
        result.source_overlap,
        result.target_overlap,
        0.45,
    )
    assert quality.auc > OVERLAP_AUC_FLOOR, quality


def _within(points, T_target_source, target_points, radius):
    return cKDTree(target_points).query(transform_points(T_target_source, points), k=1)[0] < radius
