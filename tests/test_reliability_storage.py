"""Saves are crash-safe and loads are clean: a saving process killed with SIGKILL at any of many points
leaves the old or the new state loadable, saves write only what changed, and a damaged save is refused
with the name of the damaged file."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from predator_ros.mapping import LoopClosurePipeline, LoopEvent, MappingConfig, with_updates
from predator_ros.mapping.storage import StateError

REPO = Path(__file__).resolve().parents[1]
KILL_POSITIONS = 24

# Builds the state with argv[2] keyframes and saves it to argv[1]. With argv[3] > 0 the process SIGKILLs itself
# at the argv[3]-th line of Python run during the save (in any module: numpy, json, pathlib, os, ...); with 0 it
# prints how many lines the save ran.
CHILD = r"""
import os, signal, sys
sys.path.insert(0, sys.argv[4])
from test_reliability_storage import state
pipeline = state(int(sys.argv[2]))
kill_at, lines = int(sys.argv[3]), 0
def tracer(frame, event, arg):
    global lines
    if event == "line":
        lines += 1
        if lines == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
    return tracer
sys.settrace(tracer)
pipeline.save(sys.argv[1])
sys.settrace(None)
print(lines)
"""


def never_verified(source, target, init):
    raise AssertionError("not verified here")


def state(count: int) -> LoopClosurePipeline:
    """A pipeline with `count` keyframes 2 m apart (clouds of their own) and a loop every third keyframe."""
    config = with_updates(MappingConfig(), {"pose_graph.enabled": False, "loop.min_travel": 1e6})
    pipeline = LoopClosurePipeline(config, never_verified)
    rng = np.random.default_rng(0)
    for i in range(count):
        T = np.eye(4)
        T[0, 3] = 2.0 * i
        pipeline.process_scan(float(i), rng.uniform(-20, 20, (3000, 3)), T)
    for i in range(3, count, 3):
        T = np.eye(4)
        T[0, 3] = 6.0
        pipeline.add_loop(
            LoopEvent(
                i, i - 3, float(i), float(i - 3), T, np.eye(6), 0.5, 0.5, 100, 0.5, 0.9, 0.1, True, "accepted: test"
            )
        )
    return pipeline


def summary(pipeline: LoopClosurePipeline) -> tuple:
    clouds = tuple(float(np.round(k.points.sum(), 2)) for k in pipeline.keyframes.stored())
    return pipeline.keyframes.next_id, [(loop.source_id, loop.target_id) for loop in pipeline.loops], clouds


def load(directory: Path) -> LoopClosurePipeline:
    return LoopClosurePipeline.load(directory, never_verified)


def run_child(directory: Path, count: int, kill_at: int = 0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", CHILD, str(directory), str(count), str(kill_at), str(Path(__file__).parent)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sigkill_at_any_point_of_a_save_leaves_the_old_or_the_new_state(tmp_path):
    old, new = summary(state(6)), summary(state(10))
    pristine = tmp_path / "pristine"
    state(6).save(pristine)
    shutil.copytree(pristine, tmp_path / "count")
    counted = run_child(tmp_path / "count", 10)
    assert counted.returncode == 0, counted.stderr
    total = int(counted.stdout.split()[-1])  # the same save as below, run to its end
    assert total > 10 * KILL_POSITIONS  # positions land inside the cloud writes, the JSON writes and the commit
    outcomes = []
    for kill_at in np.linspace(1, total - 1, KILL_POSITIONS).astype(int):
        target = tmp_path / f"kill_{kill_at}"
        shutil.copytree(pristine, target)
        result = run_child(target, 10, int(kill_at))
        assert result.returncode == -signal.SIGKILL, (kill_at, result.returncode, result.stderr)
        loaded = summary(load(target))
        assert loaded in (old, new), kill_at
        outcomes.append(loaded == new)
    assert not outcomes[0] and outcomes.count(True) >= 1  # killed early: old; killed at the end: new
    assert outcomes == sorted(outcomes)  # once committed, it stays the new state
    # A later save over any of these directories works and cleans up what the killed one left.
    state(10).save(tmp_path / f"kill_{kill_at}")
    assert not list((tmp_path / f"kill_{kill_at}").rglob("*.tmp"))


def test_a_save_writes_only_what_changed(tmp_path):
    pipeline = state(6)
    pipeline.save(tmp_path)
    written = {path: path.stat().st_mtime_ns for path in (tmp_path / "clouds").iterdir()}
    pipeline.add_loop(LoopEvent(5, 1, 5.0, 1.0, np.eye(4), np.eye(6), 0.5, 0.5, 100, 0.5, 0.9, 0.1, True, "accepted"))
    pipeline.save(tmp_path)
    assert {path: path.stat().st_mtime_ns for path in (tmp_path / "clouds").iterdir()} == written
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["generation"] == 2 and sorted(p.name for p in tmp_path.iterdir()) == [
        "clouds",
        "config.2.yaml",
        "keyframes.2.json",
        "loops.2.json",
        "manifest.json",
    ]
    assert summary(load(tmp_path)) == summary(pipeline)


@pytest.fixture
def saved(tmp_path) -> Path:
    state(6).save(tmp_path / "state")
    return tmp_path / "state"


def first_cloud(directory: Path) -> Path:
    return sorted((directory / "clouds").glob("*.npy"))[0]


@pytest.mark.parametrize("damage", ["empty cloud", "half cloud", "old loops", "version 99", "missing keyframes"])
def test_a_damaged_save_is_refused_naming_the_file(saved, damage):
    manifest = json.loads((saved / "manifest.json").read_text())
    if damage == "empty cloud":
        damaged = first_cloud(saved)
        damaged.write_bytes(b"")
    elif damage == "half cloud":
        damaged = first_cloud(saved)
        damaged.write_bytes(damaged.read_bytes()[:500])
    elif damage == "old loops":  # the loops of another generation under this one's name
        damaged = saved / manifest["loops"]
        damaged.write_text(json.dumps({"loops": json.loads(damaged.read_text())["loops"][:0]}))
    elif damage == "version 99":
        damaged = saved / "manifest.json"
        damaged.write_text(json.dumps({**manifest, "version": 99}))
    else:
        damaged = saved / manifest["keyframes"]
        damaged.unlink()
    with pytest.raises(StateError) as error:
        load(saved)
    assert str(damaged) in str(error.value) and "\n" not in str(error.value), str(error.value)
