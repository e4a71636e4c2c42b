"""Training data preparation (generate, cache, mine) and the pair dataset on a tiny generated sequence."""

import numpy as np
import pytest
import yaml

from predator_ros.config import ConfigError
from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pair_io import load_pairs
from predator_ros.training.augment import AugmentConfig
from predator_ros.training.config import TrainConfig
from predator_ros.training.data_spec import DataSpec, SequenceSpec, cache_dir, pairs_path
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
    drive = load_pairs(pairs_path(root, "00", "drive"))
    assert mined and drive
    kitti = KittiSequence(root, "00")
    for pair in mined + drive:
        assert pair.overlap >= spec.min_overlap and pair.bucket in ("10-30", "30-60", ">60")
        expected = np.linalg.inv(kitti.poses[pair.target]) @ kitti.poses[pair.source]
        np.testing.assert_allclose(pair.T_target_source, expected, atol=1e-9)
    distances = [np.linalg.norm(kitti.poses[p.source][:3, 3] - kitti.poses[p.target][:3, 3]) for p in drive]
    assert min(distances) >= 8.0 and max(distances) <= 25.0


def test_pair_origins_choose_the_pairs_trained_on(tiny):
    """Pairs by origin; config/train_cpu_curriculum.yaml (part B) trains and validates on both kinds."""
    root, spec = tiny
    mined, drive = (load_pairs(pairs_path(root, "00", origin)) for origin in ("mined", "drive"))
    for origins, expected in ((["drive"], drive), (["mined"], mined), (["mined", "drive"], mined + drive)):
        data = PairDataset(spec, "train", root, origins)
        assert [(r.pair.source, r.pair.target) for r in data.refs] == [(p.source, p.target) for p in expected]
        assert {r.origin for r in data.refs} == set(origins)
    config = TrainConfig.from_yaml("config/train_cpu_curriculum.yaml")
    assert config.pair_origins == config.validation.pair_origins == ["mined", "drive"]
    for bad in ([], ["revisits"]):
        with pytest.raises(ConfigError, match="pair_origins"):
            TrainConfig(pair_origins=bad)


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


def test_a_sequence_share_gives_a_sequence_its_share_of_the_draws(tiny):
    """adapt's rehearsal drives get their share of the pairs drawn, however many pairs the other sequences have."""
    root, spec = tiny
    two = spec.replace(splits={"train": [*spec.sequences("train"), SequenceSpec(sequence="01", seed=9, scans=1)]})
    (root / "pairs" / "01.csv").write_bytes(pairs_path(root, "00").read_bytes())  # the same pairs under another name
    data = PairDataset(two, "train", root, ["mined"])
    sequences = np.array([r.sequence for r in data.refs])
    for share in (0.2, 0.5, 0.9):
        weights = data.weights({"30-60": 0.5, ">60": 0.5}, {"01": share})
        assert np.isclose(weights[sequences == "01"].sum(), share) and np.isclose(weights.sum(), 1.0)
    assert np.isclose(data.weights(None, {"01": 0.25})[sequences == "01"].sum(), 0.25)
    with pytest.raises(ValueError, match="unknown sequences"):
        data.weights(None, {"02": 0.5})


def test_prepare_refuses_a_sequence_generated_with_other_options(tiny):
    root, spec = tiny
    meta = yaml.safe_load((root / "sequences" / "00" / "synthetic.yaml").read_text())
    assert (meta["lidar"], meta["motion_distortion"], meta["dynamic_objects"]) == ("vlp16", False, 0)
    changed = spec.sequences("train")[0].replace(dynamic_objects=3)
    with pytest.raises(ValueError, match=r"generated with dynamic_objects 0 \(spec: 3\); remove sequences/00"):
        prepare_sequence(root, spec, changed, progress=False)


def test_sequence_spec_takes_a_lidar_by_name_and_rejects_unknown_ones():
    spec = SequenceSpec(sequence="10", seed=1, lidar="pandar40", sensor_height=1.5, range_noise=0.03)
    lidar = spec.lidar_config()
    assert (lidar.name, lidar.beams, lidar.sensor_height, lidar.range_noise) == ("pandar40", 40, 1.5, 0.03)
    assert SequenceSpec(sequence="10", seed=1, beams=128).lidar_config().name == "os128"
    assert SequenceSpec(sequence="10", seed=1).generator_settings()["lidar"] == "hdl64"  # the default as before
    with pytest.raises(
        ConfigError, match=r"lidar: unknown LiDAR 'velodyne'; choose one of \['hdl32', 'hdl32_measured', 'hdl64'"
    ):
        SequenceSpec(sequence="10", seed=1, lidar="velodyne")
    with pytest.raises(ConfigError, match="beams: unknown LiDAR 48"):
        SequenceSpec(sequence="10", seed=1, beams=48)
    with pytest.raises(ConfigError, match="lidar 'os128' has 128 beams, not 32"):
        SequenceSpec(sequence="10", seed=1, lidar="os128", beams=32)
    with pytest.raises(ConfigError, match="dynamic_objects"):
        SequenceSpec(sequence="10", seed=1, dynamic_objects=-1)


def test_the_shipped_split_keeps_its_first_sequences_and_holds_out_styles_and_sensors():
    spec = DataSpec.from_yaml("config/training_data.yaml")
    widened = ("motion_distortion", "dynamic_objects", "clutter_scale", "lidar", "sensor_height", "range_noise")
    for split in ("train", "val", "test"):
        for seq in spec.sequences(split):
            if int(seq.sequence) <= 9:  # generated before the options existed: all off
                assert not seq.model_fields_set & set(widened), seq.sequence
    train_styles = {s.style for split in ("train", "val") for s in spec.sequences(split)}
    train_lidars = {s.lidar_config().name for split in ("train", "val") for s in spec.sequences(split)}
    assert not train_styles & {"rural", "campus"} and not train_lidars & {"vlp16", "os64"}
    shift = next(s for s in spec.sequences("test") if s.sequence == "16")
    assert shift.style == "campus" and shift.lidar == "os64" and shift.motion_distortion and shift.dynamic_objects
