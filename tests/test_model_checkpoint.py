"""Checkpoints and configs: bit-exact round trips, weights_only loading, clear errors."""

import pytest
import torch
from registration_scene import scan_pair

from predator_ros.model import CheckpointError, ModelConfig, PredatorModel, load_checkpoint, save_checkpoint
from predator_ros.registration import DEFAULT_WEIGHTS


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(3)
    cfg = ModelConfig.cpu_lean().replace(neighbor_limits=[21, 22, 23, 24])
    return PredatorModel(cfg)


@pytest.fixture
def saved(model, tmp_path):
    path = tmp_path / "model.pt"
    save_checkpoint(path, model, {"epoch": 7, "metrics": {"rr": 0.9}, "history": [1.0, 2.0]})
    return path


def test_round_trip_is_bit_exact(model, saved):
    loaded, extra = load_checkpoint(saved)
    assert extra == {"epoch": 7, "metrics": {"rr": 0.9}, "history": [1.0, 2.0]}
    assert loaded.cfg == model.cfg and loaded.cfg.neighbor_limits == [21, 22, 23, 24]
    source, target = scan_pair(seed=6, max_range=8.0)[:2]
    with torch.inference_mode():
        a, b = model(source, target), loaded(source, target)
    for side in ("source", "target"):
        for name in ("descriptors", "overlap", "matchability", "coarse_cross_overlap"):
            assert torch.equal(getattr(getattr(a, side), name), getattr(getattr(b, side), name))


def test_file_loads_with_weights_only(saved):
    data = torch.load(saved, weights_only=True)
    assert (
        data["config"]["neighbor_limits"] == [21, 22, 23, 24] and "encoder.levels.0.0.conv.weight" in data["state_dict"]
    )


def test_corrupted_files_raise(saved, tmp_path):
    raw = bytearray(saved.read_bytes())
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(raw[: len(raw) // 2])
    flipped = tmp_path / "flipped.pt"
    raw[len(raw) // 2] ^= 0xFF  # inside the weight data
    flipped.write_bytes(raw)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    for path in (truncated, flipped, garbage, tmp_path / "missing.pt"):
        with pytest.raises(CheckpointError):
            load_checkpoint(path)


def test_mismatched_files_raise(model, saved, tmp_path):
    data = torch.load(saved, weights_only=True)
    cases = {
        "format": {**data, "format": "someone-else/3"},
        "config": {**data, "config": {**data["config"], "gnn_dim": 64}},
        "keys": {**data, "config": {**data["config"], "no_such_option": 1}},
    }
    for name, content in cases.items():
        path = tmp_path / f"{name}.pt"
        torch.save(content, path)
        with pytest.raises(CheckpointError):
            load_checkpoint(path)
    other = PredatorModel(model.cfg.replace(first_dim=16))
    state = other.state_dict()  # weights of another width under a correct digest
    from predator_ros.model.checkpoint import _digest

    path = tmp_path / "shapes.pt"
    torch.save({**data, "state_dict": state, "digest": _digest(data["config"], state)}, path)
    with pytest.raises(CheckpointError, match="does not fit"):
        load_checkpoint(path)


def test_extra_must_be_plain(model, tmp_path):
    with pytest.raises(CheckpointError):
        save_checkpoint(tmp_path / "x.pt", model, {"optimizer": object()})
    assert not (tmp_path / "x.pt").exists()


def test_config_yaml_round_trip(tmp_path):
    for cfg in (ModelConfig.cpu_lean(), ModelConfig.kitti_paper()):
        path = tmp_path / "cfg.yaml"
        cfg.to_yaml(path)
        assert ModelConfig.from_yaml(path) == cfg
    path.write_text("voxel_size: 0.3\nwrong_key: 1\n")
    with pytest.raises(ValueError, match="wrong_key"):
        ModelConfig.from_yaml(path)
    with pytest.raises(ValueError):
        ModelConfig(level_dims=[64, 128])


def test_configs_of_older_checkpoints_load_without_their_unused_optim_section():
    """Checkpoints before the optimiser moved to TrainConfig hold `optim` (the shipped weights among them)."""
    legacy = {**ModelConfig.cpu_lean().to_dict(), "optim": {"learning_rate": 0.05, "epochs": 150}}
    assert ModelConfig.from_dict(legacy) == ModelConfig.cpu_lean()
    assert "optim" not in ModelConfig.cpu_lean().to_dict()
    assert "optim" in torch.load(DEFAULT_WEIGHTS, weights_only=True)["config"]
    model, _ = load_checkpoint(DEFAULT_WEIGHTS)
    assert ModelConfig.from_dict(model.cfg.to_dict()) == model.cfg
