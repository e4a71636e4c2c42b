"""The training loop on tiny generated data: it learns, resumes exactly and stops cleanly."""

import numpy as np
import pytest
import torch

from predator_ros.model import load_checkpoint, save_checkpoint
from predator_ros.training.curves import read_rows
from predator_ros.training.trainer import Trainer
from tests.training_helpers import make_tiny_data, tiny_train_config


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    return make_tiny_data(tmp_path_factory.mktemp("tiny_train_data"))


def test_steps_on_one_pair_reduce_the_loss(spec_path, tmp_path):
    still = {"max_yaw_deg": 0, "max_tilt_deg": 0, "jitter_sigma": 0, "scale_min": 1, "scale_max": 1, "max_points": 1500}
    cfg = tiny_train_config(spec_path, tmp_path, augment=still)
    trainer = Trainer(cfg, device="cpu", progress_bar=False)
    trainer.weights = np.eye(len(trainer.train_set))[0]  # always the same pair
    losses = [trainer.train_step()["total"] for _ in range(8)]
    assert all(np.isfinite(losses))
    assert np.mean(losses[-2:]) < 0.9 * losses[0], losses


def test_resume_continues_identically(spec_path, tmp_path):
    # SGD: an update is linear in the gradient, so round-off cannot be amplified (Adam normalises the
    # round-off noise of near-zero gradients, e.g. biases before instance norm, to full-size steps).
    cfg = tiny_train_config(spec_path, tmp_path, optimizer={"name": "sgd", "learning_rate": 0.01, "momentum": 0.9})
    first = Trainer(cfg, device="cpu", progress_bar=False)
    first.fit(max_steps=2)
    assert first.progress.step == 2 and (tmp_path / "last.pt").is_file()
    expected = [first.train_step()["total"] for _ in range(2)]
    resumed = Trainer(cfg, device="cpu", resume=tmp_path / "last.pt", progress_bar=False)
    assert resumed.progress.step == 2
    got = [resumed.train_step()["total"] for _ in range(2)]
    assert got == pytest.approx(expected, rel=1e-5)
    for a, b in zip(first.model.parameters(), resumed.model.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert [r["step"] for r in read_rows(tmp_path / "train.csv")] == [1.0, 2.0]  # rows logged before the resume point


def test_max_minutes_stop_writes_a_checkpoint_and_exports_best(spec_path, tmp_path):
    cfg = tiny_train_config(spec_path, tmp_path, validation={"pairs": 2, "every_minutes": 1e-4})
    trainer = Trainer(cfg, device="cpu", progress_bar=False)
    progress = trainer.fit(max_minutes=0.05)
    assert 1 <= progress.step < cfg.epochs * cfg.pairs_per_epoch
    resumed = Trainer(cfg, device="cpu", resume=tmp_path / "last.pt", progress_bar=False)
    assert resumed.progress.step == progress.step
    model, extra = load_checkpoint(tmp_path / "best.pt")  # the shipped-weights format
    assert model.cfg.neighbor_limits == trainer.model.cfg.neighbor_limits  # calibrated limits are frozen in
    assert 0.0 <= extra["validation"]["registration_recall"] <= 1.0
    assert (tmp_path / "val.csv").is_file() and (tmp_path / "curves.png").is_file()
    assert resumed.progress.best_step == trainer.progress.best_step >= 0  # same validation pairs: selection kept
    widened = tiny_train_config(spec_path, tmp_path, validation={"pairs": 3, "every_minutes": 1e-4})
    reselected = Trainer(widened, device="cpu", resume=tmp_path / "last.pt", progress_bar=False)
    assert reselected.progress.best_step == -1 and reselected.progress.best_metric == float("-inf")
    assert len(reselected.progress.validation_pairs) == 3


def test_matchability_switch_turns_on_and_is_saved(spec_path, tmp_path):
    always = tiny_train_config(spec_path, tmp_path / "always", model_overrides={"loss": {"matchability_switch": -1.0}})
    assert Trainer(always, device="cpu", progress_bar=False).loss_fn.matchability_enabled  # < 0: from the first step
    # 0: on once a full window of steps has been seen (the mean matched fraction is at least 0)
    cfg = tiny_train_config(
        spec_path, tmp_path, model_overrides={"loss": {"matchability_switch": 0.0}}, switch_window=3
    )
    trainer = Trainer(cfg, device="cpu", progress_bar=False)
    trainer.fit(max_steps=2)
    assert not trainer.progress.matchability_enabled  # needs a full window of steps
    trainer.fit(max_steps=1)
    assert trainer.progress.matchability_enabled and trainer.progress.matchability_step == 2
    resumed = Trainer(cfg, device="cpu", resume=tmp_path / "last.pt", progress_bar=False)
    assert resumed.progress.matchability_enabled and resumed.loss_fn.matchability_enabled


def test_l2_sp_keeps_a_fine_tuning_near_its_starting_weights(spec_path, tmp_path):
    """The same SGD steps from the same start: with the L2-SP penalty the weights end nearer the start, and the
    penalty (zero at the start) is logged."""
    start = Trainer(tiny_train_config(spec_path, tmp_path / "start"), device="cpu", progress_bar=False)
    save_checkpoint(tmp_path / "start.pt", start.model, {})
    w0 = [p.detach().clone() for p in start.model.parameters()]
    distances, penalties = [], []
    for l2_sp in (0.0, 20.0):
        cfg = tiny_train_config(
            spec_path,
            tmp_path / str(l2_sp),
            init_weights=str(tmp_path / "start.pt"),
            l2_sp=l2_sp,
            optimizer={"name": "sgd", "learning_rate": 0.01, "momentum": 0.0},
        )
        trainer = Trainer(cfg, device="cpu", progress_bar=False)
        penalties.append([trainer.train_step().get("l2_sp", 0.0) for _ in range(5)])
        distances.append(sum(float(((p - q) ** 2).sum()) for p, q in zip(trainer.model.parameters(), w0)))
    assert penalties[0] == [0.0] * 5 and penalties[1][0] == 0.0 and penalties[1][-1] > 0.0
    assert distances[1] < 0.5 * distances[0], distances
