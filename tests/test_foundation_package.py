"""The installed package is where ROS tools look: ament index, share/ files, executables, config."""

from __future__ import annotations

import ast
import re
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory, get_packages_with_prefixes

import predator_ros
from predator_ros.ros.registrar_node import RegistrarNode

REPO = Path(__file__).resolve().parents[1]
ROS_DEFAULT_PARAMETERS = {"use_sim_time", "start_type_description_service"}


def test_ament_index_finds_the_share_directory_with_package_xml_and_config():
    share = Path(get_package_share_directory("predator_ros"))
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    installed = sorted(p.name for p in (share / "config").glob("*.yaml"))
    assert installed == sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    assert "registrar.yaml" in installed
    for name in installed:
        assert (share / "config" / name).read_text() == (REPO / "config" / name).read_text(), (
            f"installed config/{name} is stale: run make setup"
        )


def test_interface_packages_are_indexed_with_the_package():
    packages = get_packages_with_prefixes()
    for name in ("predator_ros", "predator_ros_interfaces", "tf2_msgs", "sensor_msgs"):
        assert name in packages, f"{name} missing from the ament index"
    assert get_package_prefix("predator_ros") == get_package_prefix("predator_ros_interfaces")


def test_package_xml_declares_an_ament_python_package_of_this_version():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == "predator_ros"
    assert root.findtext("version") == predator_ros.__version__
    assert root.find("export/build_type").text == "ament_python"
    depends = {element.text for element in root.iter() if element.tag.endswith("depend")}
    assert {
        "rclpy",
        "sensor_msgs",
        "geometry_msgs",
        "nav_msgs",
        "std_msgs",
        "visualization_msgs",
        "tf2_msgs",
        "predator_ros_interfaces",
        "python3-numpy",
        "python3-scipy",
    } <= depends
    interfaces = ET.parse(REPO / "predator_ros_interfaces" / "package.xml").getroot()
    assert interfaces.findtext("version") == predator_ros.__version__
    assert interfaces.find("export/build_type").text == "ament_cmake"


# Import name -> rosdep key, for what is not a ROS package of the same name; optional imports are None.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "torch": "python3-torch",
    "open3d": "python3-open3d",
    "gtsam": "python3-gtsam",
    "rosbags": "python3-rosbags",
    "pydantic": "python3-pydantic",
    "yaml": "python3-yaml",
    "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib",
    "typer": "python3-typer",
    "kiss_icp": "python3-kiss-icp-pip",
    "kiss_matcher": "python3-kiss-matcher-pip",
    "ray": "python3-ray-pip",
    "map_closures": None,
}


def imported_top_level_modules() -> set[str]:
    """Top-level modules the package imports, and ROS packages whose types it names ('pkg/msg/Type')."""
    names = set()
    for path in (REPO / "predator_ros").rglob("*.py"):
        source = path.read_text()
        names.update(re.findall(r"\b(\w+_(?:msgs|srvs|interfaces))/(?:msg|srv)/[A-Z]", source))
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"predator_ros"}


def test_package_xml_declares_every_import_and_nothing_else():
    root = ET.parse(REPO / "package.xml").getroot()
    runtime = {element.text for element in root if element.tag in ("depend", "exec_depend")}
    needed = {ROSDEP_KEYS.get(name, name) for name in imported_top_level_modules()} - {None}
    assert needed == runtime, f"missing: {sorted(needed - runtime)}, unused: {sorted(runtime - needed)}"


def test_registrar_executable_is_installed():
    executable = Path(sysconfig.get_path("scripts")) / "registrar"
    assert executable.is_file()
    assert "predator_ros.ros.registrar_node" in executable.read_text()


def test_shipped_registrar_config_sets_exactly_the_node_parameters(make_node):
    path = Path(get_package_share_directory("predator_ros")) / "config" / "registrar.yaml"
    values = yaml.safe_load(path.read_text())["registrar"]["ros__parameters"]
    # A classical method lets the node start whether or not trained weights are installed; the
    # command-line override wins over the file, so that one key is compared against the override.
    override = {"verification.method": "fpfh_ransac"}
    node = make_node(
        RegistrarNode, cli_args=["--ros-args", "--params-file", str(path), "-p", "verification.method:=fpfh_ransac"]
    )
    declared = set(node.list_parameters([], 0).names) - ROS_DEFAULT_PARAMETERS
    assert declared == set(values), "config/registrar.yaml and the node's parameters differ"
    for name, value in {**values, **override}.items():
        assert node.get_parameter(name).value == value
