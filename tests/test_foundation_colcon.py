"""The README's ROS workspace path: colcon (colcon-common-extensions from PyPI) builds this package and its
interfaces from a copy of the repository, and `ros2 run`'s executable, install/predator_ros/lib/predator_ros/
registrar, starts the node from the colcon install and listens."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Not sources: environments, outputs, checkpoints and the 23 MB sample bag (the install only copies it).
NOT_SOURCES = shutil.ignore_patterns(
    ".git", ".venv", "build", "install", "log", "runs", "train_state", "__pycache__", "*.egg-info", "sample_drive"
)

pytestmark = [pytest.mark.slow, pytest.mark.skipif(shutil.which("colcon") is None, reason="colcon not installed")]


def test_colcon_builds_the_workspace_and_the_registrar_starts_from_it(tmp_path):
    source = tmp_path / "src" / "predator_ros"
    shutil.copytree(REPO, source, ignore=NOT_SOURCES)
    env = dict(os.environ, CMAKE_PREFIX_PATH=sys.prefix, AMENT_PREFIX_PATH=sys.prefix, PYTHONFAULTHANDLER="1")
    build = subprocess.run(
        [
            "colcon",
            "build",
            "--base-paths",
            str(source),
            str(source / "predator_ros_interfaces"),
            "--event-handlers",
            "console_cohesion-",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "2 packages finished" in build.stdout
    registrar = tmp_path / "install" / "predator_ros" / "lib" / "predator_ros" / "registrar"
    assert registrar.is_file()
    # As `ros2 run` would: in the workspace's environment, the module must come from the colcon install.
    setup = f". {tmp_path / 'install' / 'setup.bash'}"
    where = subprocess.run(
        ["bash", "-c", f"{setup} && python3 -c 'import predator_ros; print(predator_ros.__file__)'"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert where.stdout.strip().startswith(str(tmp_path / "install" / "predator_ros")), where.stdout + where.stderr
    start = f"{setup} && exec {registrar} --ros-args -p verification.method:=fpfh_ransac"
    node = subprocess.Popen(
        ["bash", "-c", start],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline, output = time.monotonic() + 60, ""
        while "listening on" not in output and time.monotonic() < deadline and node.poll() is None:
            output += node.stdout.readline()
        assert "listening on /points" in output, output
    finally:
        os.killpg(node.pid, signal.SIGINT)
        try:
            rest, _ = node.communicate(timeout=30)  # read on: a node blocked writing to a full pipe would never stop
        except subprocess.TimeoutExpired:  # stuck: where (faulthandler prints every thread's stack on SIGABRT)
            os.killpg(node.pid, signal.SIGABRT)
            rest = node.communicate(timeout=30)[0] or ""
            pytest.fail(f"the registrar did not stop within 30 s of SIGINT:\n{output}{rest}")
    assert node.returncode == 0, output + rest
