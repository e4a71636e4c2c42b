"""The registration evaluation (evaluation/registration.py) on a tiny generated sequence: pairs, groups,
methods, the back-end sweep and deskewed clouds."""

import shutil

import numpy as np
import pytest
import torch
import yaml
from training_helpers import make_tiny_data

from predator_ros.benchmarks.registration import sweep_table
from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pairs import ScanPair
from predator_ros.evaluation.registration import (
    BenchmarkPair,
    Clouds,
    back_end_grid,
    build_method,
    group_order,
    pair_groups,
    run_methods,
    run_sweep,
    select_pairs,
    summarize,
    summarize_sweep,
)
from predator_ros.geometry.transforms import make_transform
from predator_ros.model import ModelConfig, PredatorModel


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench") / "data"
    make_tiny_data(root)
    return root


def test_constructed_easy_pair_succeeds_and_wrong_ground_truth_fails(data_root):
    easy = BenchmarkPair("00", ScanPair(5, 5, np.eye(4), 1.0, "kitti10m", ">60"), ("kitti10m",))
    far = make_transform(np.eye(3), np.array([10.0, 0.0, 0.0]))
    wrong = BenchmarkPair("00", ScanPair(5, 5, far, 1.0, "kitti10m", ">60"), ("overlap >60",))
    methods = {name: build_method(name) for name in ("icp", "fpfh_ransac")}
    records = run_methods([easy, wrong], Clouds(data_root, cached=True), methods, progress=False)
    rows = {(r["method"], r["group"]): r for r in summarize(records)}
    assert rows[("icp", "kitti10m")]["recall_refined"] == 1.0
    assert rows[("fpfh_ransac", "kitti10m")]["recall_ransac"] == 1.0
    assert rows[("fpfh_ransac", "kitti10m")]["rte_ransac"] < 0.05
    assert rows[("fpfh_ransac", "kitti10m")]["inlier_ratio"] > 0.5
    assert rows[("icp", "overlap >60")]["recall_refined"] == 0.0
    assert rows[("fpfh_ransac", "overlap >60")]["rte_ransac"] is None  # no success to average


def test_pair_selection_is_seeded_and_capped(data_root):
    first = select_pairs(data_root, ["00"], 2, seed=1)
    again = select_pairs(data_root, ["00"], 2, seed=1)
    assert [(p.pair.source, p.pair.target) for p in first] == [(p.pair.source, p.pair.target) for p in again]
    pools = [p.groups[0] for p in first]
    assert all(pools.count(g) <= 2 for g in set(pools))
    assert "kitti10m" in pools and any(g.startswith("overlap ") for g in pools)
    only = select_pairs(data_root, ["00"], None, seed=1, only_pools=["kitti10m"])
    assert only and all(p.groups == ("kitti10m",) for p in only) and len(only) >= pools.count("kitti10m")


def test_sweep_solves_one_network_output_with_every_back_end(data_root):
    torch.manual_seed(0)
    easy = BenchmarkPair("00", ScanPair(5, 5, np.eye(4), 1.0, "kitti10m", ">60"), ("kitti10m",))
    grid = back_end_grid(mutual=(True,), samples=(300, 100), sampling=("prob_om",))
    records = run_sweep(
        [easy], Clouds(data_root, cached=True), {"random": PredatorModel(ModelConfig.cpu_lean())}, grid, progress=False
    )
    rows = summarize_sweep(records)
    settings = [("random", "mutual", n, "prob_om", e) for n in (300, 100) for e in ("ransac", "robin_gnc")]
    assert list(dict.fromkeys(r["setting"] for r in rows)) == settings
    assert all(
        0.0 <= r["recall_ransac"] <= 1.0 and 0 < r["time_backend"] < r["time_encoded"] < r["time_oneshot"] for r in rows
    )
    table = sweep_table(rows)
    assert "| random | mutual | 100 | prob_om | robin_gnc |" in table and "RR kitti10m (1)" in table


def test_low_overlap_pairs_get_their_own_group():
    low = ScanPair(1, 2, np.eye(4), 0.15, "loop", "10-30")
    assert pair_groups(low, False) == ("overlap 10-30", "overlap <20", "loop", "loop 10-30")
    assert pair_groups(ScanPair(1, 2, np.eye(4), 0.25, "kitti10m", "10-30"), True) == ("overlap 10-30",)
    assert sorted(["loop", "overlap <20", "overlap 30-60", "overlap 10-30"], key=group_order) == [
        "overlap 10-30",
        "overlap <20",
        "overlap 30-60",
        "loop",
    ]


def test_deskewed_clouds_move_only_the_scans_of_a_swept_sequence(data_root, tmp_path):
    swept = tmp_path / "swept"
    shutil.copytree(data_root / "sequences", swept / "sequences")
    shutil.copytree(data_root / "poses", swept / "poses")
    meta = swept / "sequences" / "00" / "synthetic.yaml"
    meta.write_text(yaml.safe_dump({**yaml.safe_load(meta.read_text()), "motion_distortion": True}))
    raw, deskewed, plain = Clouds(swept), Clouds(swept, deskew=True), Clouds(data_root, deskew=True)
    np.testing.assert_array_equal(plain("00", 10), raw("00", 10))  # not swept: as it is
    np.testing.assert_array_equal(deskewed("00", 1), raw("00", 1))  # no two steps before it
    poses = KittiSequence(swept, "00").poses
    step = np.linalg.norm(poses[10, :3, 3] - poses[9, :3, 3])
    moved = np.linalg.norm(deskewed("00", 10) - raw("00", 10), axis=1)
    # The last points of the sweep move by about the step driven, the first not at all.
    assert moved.min() < 0.05 * step and 0.7 * step < np.percentile(moved, 99) < 1.5 * step
    with pytest.raises(ValueError, match="raw scans"):
        Clouds(swept, cached=True, deskew=True)
