from glob import glob

from setuptools import find_packages, setup

package_name = "predator_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, package_name + ".*"]),
    data_files=[
        # The ament index marker lets ament_index_python / `ros2 run` find the installed share directory.
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.rviz") + glob("config/*.json")),
        # The demo and `predator-ros benchmark replay` read the sample bag from here (predator_ros.share).
        ("share/" + package_name + "/bags/sample_drive", glob("bags/sample_drive/*")),
        ("share/" + package_name + "/bags/sample_drive_reverse", glob("bags/sample_drive_reverse/*")),
    ],
    # The kernel points and shipped weights are read by filesystem path, so install unzipped.
    package_data={"predator_ros.model": ["kernel_points_k15.npy"], "predator_ros.weights": ["*.pt"]},
    install_requires=["setuptools", "typer"],
    zip_safe=False,
    maintainer="predator_ros maintainers",
    maintainer_email="predator_ros@example.com",
    description="LiDAR loop closure with PREDATOR overlap-aware point-cloud registration",
    license="MIT",
    entry_points={
        "console_scripts": [
            "registrar = predator_ros.ros.registrar_node:main",
            "predator-ros = predator_ros.cli:main",
            "replay_bag = predator_ros.replay.command:main",  # = predator-ros replay
        ],
    },
)
