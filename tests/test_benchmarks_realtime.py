"""predator-ros benchmark realtime end to end: the fixture bag into a real registrar process at its rate,
and offline; the section, its result file and the README row it renders."""

from __future__ import annotations

import json

from replay_fixtures import revisit_bag

from predator_ros.benchmarks import realtime


def test_benchmark_plays_a_bag_into_a_node_and_reports_clouds_loops_and_cpu(tmp_path, capsys):
    benchmarks = tmp_path / "BENCHMARKS.md"
    benchmarks.write_text("# Benchmarks\n\n## Node\n\nkeep me\n\n## Replay\n")
    arguments = [str(revisit_bag()), "--runs", "1", "--drift", "0.02,0.02", "--out", str(tmp_path / "runs")]
    arguments += ["--param", "loop.min_time_gap:=5.0", "--param", "verification.method:=icp"]
    assert realtime.main([*arguments, "--write-markdown", str(benchmarks)]) == 0
    text = benchmarks.read_text()
    assert text.index("keep me") < text.index("### Real time at the defaults") < text.index("## Replay")
    result = json.loads((tmp_path / "data" / "realtime.json").read_text())
    (drive,) = result["drives"]
    fast, (run,) = drive["fast"], drive["runs"]
    assert run["sent"] == run["reached"] == run["processed"] == 42 and run["shed"] == 0  # 16 beams keep up
    assert fast["correct"] >= 1 and fast["false"] == run["false"] == 0 and run["correct"] >= 1
    cpu = run["cpu_during_bag"]  # from the node's ~/stats around the bag, and the player's own
    assert cpu["node_s"] > 0.5 and cpu["children_s"] > 0 and cpu["player_s"] > 0
    assert cpu["window_s"] >= run["bag_s"] > 10
    ((what, result_text, section),) = realtime.readme_rows(result)
    assert "odometry topic (drift 0.02,0.02)" in what and "clouds processed 42/42" in result_text
    assert "| realtime 1 | 42 / 42 (0) |" in capsys.readouterr().out


def test_node_parameters_become_the_fast_replays_options():
    options = realtime.fast_options(
        ["loop.search_radius:=40.0", "verification.method:=icp", "verification.niceness:=5"]
    )
    assert options == ["--set", "loop.search_radius=40.0", "--method", "icp"]
