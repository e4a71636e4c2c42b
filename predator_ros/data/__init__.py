"""Data layer: KITTI odometry I/O, the synthetic LiDAR world, scan pairs and overlap."""
