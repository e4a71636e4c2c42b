"""`predator-ros adapt`: pseudo ground truth from a drive, held-out stretches, clear errors on bags it cannot
use, the real HDL-64E drive of ../shared/real end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from replay_fixtures import revisit_bag, write_bag
from test_data_real_scans import drive_bag, real  # noqa: F401 - the real drive as a bag (fixtures)
from typer.testing import CliRunner

from predator_ros.adapt.config import AdaptConfig
from predator_ros.adapt.fine_tune import card_paths
from predator_ros.adapt.pseudo_labels import AdaptError, OdometryOptions, held_out_scans, pseudo_label, read_drive
from predator_ros.bags.typestore import BAG_MESSAGES
from predator_ros.cli import app
from predator_ros.geometry.transforms import make_transform


def odometry_drive(count: int, step_m: float, odometry_delay_s: float = 0.0, seed: int = 0):
    """Random clouds 0.1 s apart with nav_msgs/Odometry on /odom, `step_m` apart, stamped `odometry_delay_s` late."""
    rng = np.random.default_rng(seed)
    start = 1_600_000_000 * 10**9
    for i in range(count):
        stamp = start + i * 100_000_000
        xyzi = np.column_stack([rng.uniform(-30, 30, (1500, 2)), rng.uniform(-2, 5, 1500), rng.uniform(0, 1, 1500)])
        cloud = BAG_MESSAGES.pointcloud2(xyzi, ("x", "y", "z", "intensity"), stamp, "velodyne")
        yield "/velodyne_points", "sensor_msgs/msg/PointCloud2", stamp, cloud
        odom_stamp = stamp + int(odometry_delay_s * 1e9)
        pose = make_transform(None, [i * step_m, 0.0, 0.0])
        yield "/odom", "nav_msgs/msg/Odometry", odom_stamp, BAG_MESSAGES.odometry(pose, odom_stamp, "odom", "base_link")


@pytest.fixture(scope="module")
def small_rehearsal(tmp_path_factory) -> str:
    """A `rehearsal:` section with a small 64-beam drive in a folder of this module (the default drive of 200
    scans takes a minute or two to generate)."""
    folder = tmp_path_factory.mktemp("rehearsal")
    drive = "{sequence: r64, seed: 4701, style: grid, lidar: hdl64, scans: 24, revisits: 0, cells: [2, 2]}"
    return f"rehearsal: {{folder: {folder}, drives: [{drive}], pairs: {{min_distance: 5.0, max_distance: 20.0}}}}\n"


def adapt(*args: str):
    result = CliRunner().invoke(app, ["adapt", *args, "--no-progress"])
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("count", "step_m", "delay_s", "message"),
    [
        (12, 0.0, 0.0, "shows no motion: 0.00 m driven over 12 scans"),
        (4, 1.0, 0.0, "is too short for any pair: 3.0 m driven, pairs need scans 5-40 m apart"),
        (12, 1.0, 100.0, "has no usable odometry: none of its 12 scans got a pose"),
    ],
    ids=["no_motion", "too_short", "no_odometry"],
)
def test_a_bag_adapt_cannot_use_gets_one_line_and_no_weights(tmp_path, count, step_m, delay_s, message):
    bag = write_bag(tmp_path / "bag", list(odometry_drive(count, step_m, delay_s)))
    out = tmp_path / "out" / "w.pt"
    code, output = adapt(str(bag), "--out", str(out))
    assert code == 3, output
    lines = [line for line in output.splitlines() if line.strip()]
    assert lines[-1].startswith("predator-ros adapt: error: bag ") and message in lines[-1], output
    assert not out.parent.exists()  # neither weights nor a card


def test_missing_weights_are_a_usage_error(tmp_path):
    code, output = adapt(str(tmp_path / "nothing"), "--out", str(tmp_path / "w.pt"), "--weights", "none.pt")
    assert code == 2 and "--weights: no checkpoint file at none.pt" in output


def test_pseudo_ground_truth_of_a_drive_is_close_to_its_ground_truth_and_holds_stretches_out():
    """The 16-beam revisit drive (3 m between scans, 3-4k points of 0.3 m voxels, odometry = ground truth with 2 %
    drift): ICP from the drifting prior brings the kept pairs to a median under 0.1 m of the truth and none a
    metre off (recall counts 2 m as a success; measured: median 0.08, max 0.50 m); held-out and training scans
    never pair."""
    config = AdaptConfig(stretch_m=25.0, scan_spacing_m=0.5)
    drive = read_drive(revisit_bag(), OdometryOptions(), config, progress=False)
    assert drive.odometry["source"] == "ground_truth_with_drift" and len(drive.scans) == 42
    labels = pseudo_label(drive, config, progress=False)
    held = held_out_scans(drive, config)
    assert 0 < held.sum() < len(held) / 3
    assert len(labels.train) >= 15 and labels.held_out and labels.straddling > 0
    assert all(not held[p.source] and not held[p.target] for p in labels.train)
    assert all(held[p.source] and held[p.target] for p in labels.held_out)
    rte = np.array([error[0] for error in labels.truth_errors])
    assert len(rte) == len(labels.train) + len(labels.held_out)
    assert np.median(rte) < 0.1 and rte.max() < 1.0, rte
    priors = [np.linalg.norm(p.T_target_source[:3, 3]) for p in labels.train]
    assert max(priors) > 20.0  # pairs far along the path are kept, not just near ones
    # the held-out candidates under the ground truth: held out only, and they hold the pseudo-labelled ones
    truth = {(p.source, p.target): p for p in labels.held_out_truth}
    assert all(held[s] and held[t] for s, t in truth) and len(truth) >= len(labels.held_out)
    assert all(p.overlap >= config.min_overlap for p in truth.values())
    found = [(truth[(p.source, p.target)], p) for p in labels.held_out if (p.source, p.target) in truth]
    assert len(found) >= 0.8 * len(labels.held_out)
    assert all(np.linalg.norm(t.T_target_source[:3, 3] - p.T_target_source[:3, 3]) < 1.0 for t, p in found)


def test_no_fine_tuning_is_no_better_and_writes_no_weights(tmp_path):
    """Zero steps change nothing: the verdict says so, the card holds the held-out table, no weights are written."""
    config = tmp_path / "adapt.yaml"
    config.write_text("stretch_m: 25.0\nscan_spacing_m: 0.5\neval_pairs_per_bin: 2\n")
    out = tmp_path / "w.pt"
    code, output = adapt(str(revisit_bag()), "--out", str(out), "--steps", "0", "--config", str(config))
    assert code == 1, output
    assert "no better: held-out recall" in output and "weights NOT written" in output
    assert not out.exists()
    md, js = card_paths(out)
    card = json.loads(js.read_text())
    assert card["written"] is False and card["fine_tuning"]["steps"] == 0
    before, after = card["held_out"]["before"], card["held_out"]["after"]
    assert before == after and before["all"]["pairs"] >= 1
    assert "| distance | pairs | recall before | recall after |" in md.read_text()
    truth = card["held_out_ground_truth"]  # the revisit bag has ground truth: the same check against it
    assert truth["before"] == truth["after"] and truth["before"]["all"]["pairs"] >= 1
    assert "against the bag's ground truth" in md.read_text()


def test_the_real_hdl64_drive_gives_pairs_and_an_honest_verdict(drive_bag, small_rehearsal, tmp_path):  # noqa: F811
    """22 real scans, KISS-ICP poses: pairs are found and refined; about 10 m of driving holds no 80 m stretch
    out, so adapt cannot judge its weights and writes none."""
    config = tmp_path / "adapt.yaml"
    config.write_text(small_rehearsal)
    out = tmp_path / "w.pt"
    code, output = adapt(str(drive_bag), "--out", str(out), "--kiss-icp", "--steps", "2", "--config", str(config))
    assert code == 1, output
    card = json.loads(card_paths(out)[1].read_text())
    assert card["bags"][0]["odometry"] == {"source": "kiss_icp"} and card["bags"][0]["scans_read"] == 22
    assert card["pseudo_ground_truth"]["kept_train"] >= 3
    assert card["verdict"].startswith("cannot judge: no held-out pairs") and not out.exists()
    assert card["fine_tuning"]["steps"] == 2
    assert card["rehearsal"]["share"] == 0.5 and card["rehearsal"]["drives"]["r64"] >= 10


def test_rehearsal_drives_are_generated_once_and_keep_only_their_caches(small_rehearsal, tmp_path):
    """The rehearsal drive is made as make-data makes a sequence, its raw scans removed; a second run reuses it."""
    from predator_ros.adapt.fine_tune import prepare_rehearsal, rehearsal_pairs
    from predator_ros.training.data_spec import cache_dir

    config = AdaptConfig.from_dict(yaml.safe_load(small_rehearsal))
    spec = prepare_rehearsal(config, progress=False)
    folder = Path(spec.root)
    caches = sorted(cache_dir(folder, "r64", config.voxel_size, config.max_range).glob("*.npy"))
    assert len(caches) == 24 and not (folder / "sequences" / "r64" / "velodyne").exists()

    def listed(made):
        return [(p.source, p.target, p.bucket) for p in rehearsal_pairs(made, "r64")]

    pairs = listed(spec)
    assert {bucket for _, _, bucket in pairs} >= {"30-60", ">60"}
    assert any(abs(source - target) > 10 for source, target, _ in pairs)  # the pairs along the drive too
    stamps = [path.stat().st_mtime_ns for path in caches]
    again = prepare_rehearsal(config, progress=False)
    assert listed(again) == pairs and [path.stat().st_mtime_ns for path in caches] == stamps
    assert prepare_rehearsal(config.replace(rehearsal=config.rehearsal.replace(share=0.0)), progress=False) is None
    other_pairs = config.replace(rehearsal=config.rehearsal.replace(pairs=config.rehearsal.pairs.replace(every=3)))
    with pytest.raises(AdaptError, match="were made with other settings"):  # its pairs would be stale
        prepare_rehearsal(other_pairs, progress=False)


def test_a_few_minutes_on_an_unseen_8_beam_sensor_raise_held_out_recall(tmp_path):
    """A drive of the 'm8' LiDAR (8 beams, which no training sequence has): 150 fine-tuning steps from the shipped
    weights raise held-out recall at 20-40 m (docs/BENCHMARKS.md, "Adapt to an unseen sensor"), and the
    written weights load where the node and the replay load theirs."""
    from predator_ros.bags import kitti_to_bag
    from predator_ros.data.synthetic import generate_sequence
    from predator_ros.registration import PredatorRegistration

    generate_sequence(tmp_path / "kitti", "00", 2501, 420, "suburb", "m8", 1.0, 1, progress=False)
    bag = tmp_path / "bag"
    assert kitti_to_bag.main([str(tmp_path / "kitti"), "00", str(bag), "--no-progress"]) == 0
    config = tmp_path / "adapt.yaml"
    config.write_text(
        "stretch_m: 100.0\nheld_out_every: 2\npair_every: 2\ndistance_bins: [5.0, 20.0, 40.0]\neval_pairs_per_bin: 20\n"
        "train: {validation: {pairs: 0}}\nrehearsal: {share: 0.0}\n"  # every step on the 8-beam drive
    )
    out = tmp_path / "w.pt"
    code, output = adapt(str(bag), "--out", str(out), "--steps", "150", "--config", str(config))
    card = json.loads(card_paths(out)[1].read_text())
    before, after = card["held_out"]["before"]["20-40 m"], card["held_out"]["after"]["20-40 m"]
    assert before["pairs"] >= 8, card["pseudo_ground_truth"]
    assert after["recall"] >= before["recall"] + 0.1, card["held_out"]
    assert code == 0 and out.is_file(), output
    PredatorRegistration(weights=str(out))


def test_interpolation_puts_the_weights_that_share_of_the_way_from_the_start():
    import torch

    from predator_ros.adapt.fine_tune import interpolate
    from predator_ros.model import load_checkpoint
    from predator_ros.registration import DEFAULT_WEIGHTS

    start, _ = load_checkpoint(DEFAULT_WEIGHTS)
    tuned, _ = load_checkpoint(DEFAULT_WEIGHTS)
    with torch.no_grad():
        for parameter in tuned.parameters():
            parameter.add_(1.0)
    interpolate(tuned, start, 0.25)
    for (name, w), w0 in zip(tuned.named_parameters(), start.parameters()):
        torch.testing.assert_close(w - w0, torch.full_like(w0, 0.25), msg=name)
    interpolate(tuned, start, 1.0)  # the fine-tuned weights as they are
    torch.testing.assert_close(
        next(tuned.parameters()) - next(start.parameters()), torch.full_like(next(start.parameters()), 0.25)
    )
