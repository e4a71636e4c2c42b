"""The core of predator_ros imports and works without ROS: only predator_ros/ros/ touches rclpy."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy
import scipy

import predator_ros

REPO = Path(__file__).resolve().parents[1]
PACKAGE_DIR = REPO / "predator_ros"
ROS_ADAPTER_DIR = PACKAGE_DIR / "ros"

# Top-level modules that only exist in a ROS 2 environment.
_ROS_MODULE = re.compile(
    r"^(rclpy|rcl_.*|rosidl_.*|rmw.*|ament_index_python|builtin_interfaces|tf2_ros|"
    r"sensor_msgs_py|message_filters|.*_msgs|.*_srvs|.*_interfaces)$"
)

_BLOCKER = textwrap.dedent(r"""
    import importlib.abc, re, sys
    ROS = re.compile(sys.argv[1])
    class BlockRos(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if ROS.match(name.split(".")[0]):
                raise ImportError(f"blocked for this test: {name}")
    sys.meta_path.insert(0, BlockRos())
""")


def core_modules() -> list[str]:
    """Every module of predator_ros outside predator_ros.ros, found by file (namespace packages too)."""
    names = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        if ROS_ADAPTER_DIR in path.parents:
            continue
        parts = path.relative_to(REPO).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def run_python(code: str, *args: str, python: str = sys.executable) -> subprocess.CompletedProcess:
    return subprocess.run([python, "-c", code, *args], cwd=REPO, capture_output=True, text=True, timeout=120)


def test_every_core_module_imports_with_ros_blocked():
    modules = core_modules()
    assert "predator_ros.geometry.transforms" in modules
    code = (
        _BLOCKER + "\nimport importlib\nfor m in sys.argv[2:]:\n    importlib.import_module(m)\n"
        "assert 'rclpy' not in sys.modules\nprint('imported', len(sys.argv) - 2)"
    )
    result = run_python(code, _ROS_MODULE.pattern, *modules)
    assert result.returncode == 0, result.stderr
    assert f"imported {len(modules)}" in result.stdout


def test_the_blocker_really_blocks_the_ros_adapter():
    result = run_python(_BLOCKER + "\nimport predator_ros.ros.conversions", _ROS_MODULE.pattern)
    assert result.returncode != 0 and "blocked for this test: builtin_interfaces" in result.stderr


def test_imports_in_a_venv_that_has_only_numpy_and_scipy(tmp_path):
    """A real environment without any ROS package: a bare venv given just numpy and scipy."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = next((venv / "lib").glob("python3*/site-packages"))
    for module in (numpy, scipy):
        package = Path(module.__file__).parent
        for path in [package, *package.parent.glob(package.name + ".libs")]:
            (site / path.name).symlink_to(path)
    env = {"PATH": os.environ["PATH"], "PYTHONNOUSERSITE": "1"}
    code = (
        "import sys, predator_ros, predator_ros.geometry.transforms as t\n"
        "import importlib.util as u\n"
        "assert u.find_spec('rclpy') is None\n"
        "print(t.from_xyz_rpy(1, 2, 3, 0, 0, 0)[:3, 3].tolist(), predator_ros.__version__)"
    )
    result = subprocess.run(
        [str(venv / "bin" / "python"), "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["[1.0,", "2.0,", "3.0]", predator_ros.__version__]


def imported_modules(source: str) -> set[str]:
    """Top-level names of every module some Python source imports (absolute imports)."""
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_no_module_outside_predator_ros_ros_imports_ros():
    checked, offenders = 0, []
    for folder in (PACKAGE_DIR, REPO / "launchless_scripts"):
        for path in folder.rglob("*.py"):
            if ROS_ADAPTER_DIR in path.parents:
                continue
            checked += 1
            ros = sorted(name for name in imported_modules(path.read_text()) if _ROS_MODULE.match(name))
            if ros:
                offenders.append(f"{path.relative_to(REPO)}: {', '.join(ros)}")
    assert checked >= 4
    assert not offenders, "ROS imports outside predator_ros/ros/:\n" + "\n".join(offenders)


def test_the_static_check_sees_ros_imports():
    source = (
        "import rclpy.node\nfrom sensor_msgs.msg import PointCloud2\nfrom . import x\nimport numpy\n"
        "def f():\n    from predator_ros_interfaces.msg import LoopClosure\n"
    )
    ros = {name for name in imported_modules(source) if _ROS_MODULE.match(name)}
    assert ros == {"rclpy", "sensor_msgs", "predator_ros_interfaces"}


def test_every_module_in_predator_ros_ros_is_a_ros_adapter():
    """ros/ holds the node and its ROS adapters only: each of its modules imports rclpy or a message
    package at its top level (a ROS-free helper belongs in the core)."""
    not_ros = []
    for path in sorted(ROS_ADAPTER_DIR.glob("*.py")):
        if path.name == "__init__.py":
            continue
        top_level = ast.parse(path.read_text()).body
        names = imported_modules(
            ast.unparse(
                ast.Module([n for n in top_level if isinstance(n, (ast.Import, ast.ImportFrom))], type_ignores=[])
            )
        )
        if not any(_ROS_MODULE.match(name) for name in names):
            not_ros.append(path.name)
    assert not not_ros, f"ROS-free modules in predator_ros/ros/: {not_ros}"
