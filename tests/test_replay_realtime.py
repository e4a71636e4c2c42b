"""--realtime against the real registrar node over loopback DDS: the generated KITTI sequence played
in with /clock gives the same loops as --fast, and the node's outputs land in the output bag."""

from __future__ import annotations

import json
import threading
import uuid

import numpy as np
import pytest
from replay_fixtures import LOOP_SETTINGS, revisit_bag

from predator_ros.replay.command import EXIT_USAGE, main

RATE = 0.5  # bag speed; the node must verify each revisit's candidates before the next keyframe comes


@pytest.fixture
def registrar(ros_context):
    """A registrar in a namespace of its own, configured as the fast replay below, spun on a thread."""
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.parameter import Parameter

    from predator_ros.ros.registrar_node import RegistrarNode

    namespace = f"/r_{uuid.uuid4().hex[:8]}"
    parameters = {
        "verification.method": "icp",
        "odometry_topic": "odom",
        "reliability": "reliable",
        "use_sim_time": True,
        "loop.min_time_gap": 5.0,
        "keyframe.backlog_widening": 0.0,  # the fast replay never widens: keyframe ids must match it exactly
        "report_period_s": 0.3,
        "publish_period_s": 0.2,
    }
    node = RegistrarNode(
        context=ros_context,
        namespace=namespace,
        parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()],
    )
    executor = MultiThreadedExecutor(num_threads=3, context=ros_context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield namespace
    executor.shutdown()
    thread.join(timeout=30)
    node.destroy_node()


def loops(summary: dict) -> list[tuple[int, int, bool]]:
    return [(loop["source_id"], loop["target_id"], loop["accepted"]) for loop in summary["loops"]]


def test_fast_reproduces_the_loops_of_the_node_fed_in_realtime(registrar, tmp_path):
    bag = revisit_bag()
    common = ["--no-progress", "--no-plots", *LOOP_SETTINGS]
    assert main([str(bag), "--out", str(tmp_path / "fast"), "--method", "icp", *common]) == 0
    assert (
        main(
            [
                str(bag),
                "--out",
                str(tmp_path / "realtime"),
                "--realtime",
                "--rate",
                str(RATE),
                "--node-name",
                f"{registrar}/registrar",
                "--points-topic",
                f"{registrar}/points",
                "--odom-topic",
                f"{registrar}/odom",
                "--drain-timeout",
                "30",
                *common,
            ]
        )
        == 0
    )
    fast, realtime = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("fast", "realtime"))
    assert realtime["mode"] == "realtime" and realtime["method"] == "icp"  # read from the node's parameters
    assert realtime["node"]["parameters"]["loop.min_time_gap"] == 5.0
    assert any(accepted for *_, accepted in loops(fast))
    # The same loops; a target may be the neighbouring keyframe of the same place when the node's (GNC) pose-graph
    # update lands after the next search, which the fast replay always runs first.
    assert [(source, accepted) for source, _, accepted in loops(realtime)] == [
        (source, accepted) for source, _, accepted in loops(fast)
    ]
    assert all(abs(a - b) <= 2 for (_, a, _), (_, b, _) in zip(loops(realtime), loops(fast)))
    for a, b in zip(fast["loops"], realtime["loops"]):
        np.testing.assert_allclose(a["T_target_source"], b["T_target_source"], atol=1e-4)
    assert realtime["counts"]["keyframes"] == fast["counts"]["keyframes"]
    # Every cloud sent reached the node (its ~/stats counted it) and was processed; the player kept the bag's rate.
    delivered = realtime["realtime"]
    assert delivered["clouds_sent"] == fast["counts"]["scans_read"] == realtime["counts"]["scans_read"]
    assert delivered["clouds_reached_node"] == delivered["clouds_sent"] and delivered["clouds_lost"] == 0
    assert delivered["clouds_processed"] == delivered["clouds_sent"] and delivered["clouds_shed"] == 0
    assert delivered["play_wall_s"] < delivered["bag_s"] / RATE + 1.0 and delivered["max_late_s"] < 1.0
    assert realtime["evaluation"]["methods"]["icp"]["precision"] == 1.0
    ate_fast, ate_node = fast["evaluation"]["ate"], realtime["evaluation"]["ate"]
    assert ate_node["odometry_rmse_m"] == pytest.approx(ate_fast["odometry_rmse_m"], abs=1e-6)
    assert ate_node["corrected_rmse_m"] == pytest.approx(ate_fast["corrected_rmse_m"], abs=1e-3)


def test_clouds_that_never_reach_the_node_are_reported_lost_and_the_drain_ends_when_it_is_idle(
    registrar, make_node, tmp_path, capsys
):
    """The player sends into a topic the node does not listen on (another subscriber keeps it open): its ~/stats
    never count a cloud. The drain must see the node idle, not wait out --drain-timeout for clouds that never
    come, and the report must say they were lost."""
    import time

    from sensor_msgs.msg import PointCloud2

    elsewhere = f"{registrar}/elsewhere"
    make_node("other_listener").create_subscription(PointCloud2, elsewhere, lambda _: None, 10)
    started = time.monotonic()
    code = main(
        [
            str(revisit_bag()),
            "--out",
            str(tmp_path / "lost"),
            "--realtime",
            "--rate",
            "4",
            "--node-name",
            f"{registrar}/registrar",
            "--points-topic",
            elsewhere,
            "--odom-topic",
            f"{registrar}/odom",
            "--drain-timeout",
            "120",
            "--no-progress",
            "--no-plots",
        ]
    )
    assert code == 0 and time.monotonic() - started < 60.0
    delivered = json.loads((tmp_path / "lost" / "summary.json").read_text())["realtime"]
    assert delivered["clouds_sent"] == 42 and delivered["clouds_reached_node"] == 0 and delivered["clouds_lost"] == 42
    assert "42 LOST between the player and the node" in capsys.readouterr().out


def test_a_drain_cut_short_says_the_outputs_may_be_incomplete(registrar, tmp_path, capsys):
    arguments = [str(revisit_bag()), "--out", str(tmp_path / "short"), "--realtime", "--rate", "4"]
    arguments += ["--node-name", f"{registrar}/registrar", "--points-topic", f"{registrar}/points"]
    arguments += ["--odom-topic", f"{registrar}/odom", "--drain-timeout", "0.01", "--no-progress", "--no-plots"]
    assert main(arguments) == 3
    status = json.loads((tmp_path / "short" / "summary.json").read_text())["status"]
    # Which of the two reasons depends on how many ~/stats came in the 0.01 s: too few to tell, or the node busy.
    assert not status["complete"] and "--drain-timeout 0.01 s" in status["error"]
    assert "outputs may be incomplete" in status["error"] or "outputs are incomplete" in status["error"]
    assert status["error"] in capsys.readouterr().err


def test_realtime_without_a_node_says_how_to_start_one(tmp_path, capsys, monkeypatch):
    from predator_ros.ros import replay_player

    monkeypatch.setattr(replay_player, "DISCOVERY_TIMEOUT_S", 1.0)
    topic = f"/nobody_{uuid.uuid4().hex[:8]}/points"
    assert (
        main(
            [str(revisit_bag()), "--out", str(tmp_path / "out"), "--realtime", "--points-topic", topic, "--no-progress"]
        )
        == EXIT_USAGE
    )
    assert f"no registrar listens on {topic}" in capsys.readouterr().err
