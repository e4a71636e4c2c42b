"""Training data preparation (generate, cache, mine) and the pair dataset on a tiny generated sequence."""

import numpy as np
import pytest

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pair_io import load_pairs
from predator_ros.training.augment import AugmentConfig
from predator_ros.training.data_spec import DataSpec, cache_dir, pairs_path
from predator_ros.training.dataset import PairDataset, fixed_subset, step_rng
from predator_ros.training.prepare import prepare_sequence
from tests.training_helpers import make_tiny_data


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny_data")
    return root, DataSpec.from_yaml(make_tiny_data(root))


def test_caches_are_voxelised_and_cropped(tiny):
    root, spec = tiny
    kitti = KittiSequence(root, "00")
    folder = cache_dir(root, "00", spec.voxel_size, spec.max_range)
    assert len(list(folder.glob("*.npy"))) == len(kitti) == 40
    cached, raw = np.load(folder / "000005.npy"), kitti.scan(5)
    assert cached.dtype == np.float32 and 0 < len(cached) < len(raw)
    assert np.linalg.norm(cached, axis=1).max() <= spec.max_range + 1e-4
    keys = np.floor(cached / spec.voxel_size).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(cached)  # one point per voxel


def test_pairs_are_labelled_and_ground_truth_is_exact(tiny):
    root, spec = tiny
    mined = load_pairs(pairs_path(root, "00"))
    drive = load_pairs(pairs_path(root, "00").with_name("00_drive.csv"))
    assert mined and drive
    kitti = KittiSequence(root, "00")
    for pair in mined + drive:
        assert pair.overlap >= spec.min_overlap and pair.bucket in ("10-30", "30-60", ">60")
        expected = np.linalg.inv(kitti.poses[pair.target]) @ kitti.poses[pair.source]
        np.testing.assert_allclose(pair.T_target_source, expected, atol=1e-9)
    distances = [np.linalg.norm(kitti.poses[p.source][:3, 3] - kitti.poses[p.target][:3, 3]) for p in drive]
    assert min(distances) >= 8.0 and max(distances) <= 25.0


def test_prepare_is_resumable(tiny):
    root, spec = tiny
    stamp = pairs_path(root, "00").stat().st_mtime_ns
    prepare_sequence(root, spec, spec.sequences("train")[0], progress=False)  # everything exists: no work
    assert pairs_path(root, "00").stat().st_mtime_ns == stamp


def test_dataset_sampling_is_a_function_of_the_step(tiny):
    root, spec = tiny
    data = PairDataset(spec, "train")
    weights = data.weights({"30-60": 1.0, ">60": 1.0})
    assert np.isclose(weights.sum(), 1.0) and np.all(weights[data.buckets() == "10-30"] == 0)

    def draw(step):
        rng = step_rng(0, step)
        return data.sample(int(rng.choice(len(data), p=weights)), AugmentConfig(), rng)

    a, b, c = draw(7), draw(7), draw(8)
    assert np.array_equal(a.source, b.source) and np.array_equal(a.T_target_source, b.T_target_source)
    assert not np.array_equal(a.source, c.source)
    subset = fixed_subset(data, 5)
    assert subset == fixed_subset(data, 5) and len(set(subset)) == len(subset) == 5
