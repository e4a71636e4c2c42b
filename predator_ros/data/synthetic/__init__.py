"""Synthetic LiDAR worlds written as KITTI odometry sequences (training data, tests, sample bags).

    from predator_ros.data.synthetic import generate_sequence
    generate_sequence("/data/synth", "00", seed=7, num_scans=500, style="suburb", lidar=64)

Modules: styles (layout presets), roads, terrain, mesh/buildings/objects (geometry), layout
(placement), world (one ray-cast scene), trajectory (drives with revisits), lidar (sensor model),
traffic (moving cars and pedestrians), sequence (glue and KITTI writing).
"""

from predator_ros.data.synthetic.lidar import PRESETS as LIDAR_PRESETS
from predator_ros.data.synthetic.lidar import Lidar, LidarConfig, lidar_preset
from predator_ros.data.synthetic.sequence import KITTI_TR, SyntheticDrive, generate_sequence, plan_drive
from predator_ros.data.synthetic.styles import STYLES, StyleConfig
from predator_ros.data.synthetic.trajectory import count_revisit_events, find_revisits
from predator_ros.data.synthetic.world import World, build_world

__all__ = [
    "LIDAR_PRESETS",
    "Lidar",
    "LidarConfig",
    "lidar_preset",
    "KITTI_TR",
    "SyntheticDrive",
    "generate_sequence",
    "plan_drive",
    "STYLES",
    "StyleConfig",
    "count_revisit_events",
    "find_revisits",
    "World",
    "build_world",
]
