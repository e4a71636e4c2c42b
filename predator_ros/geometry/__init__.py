"""ROS-free geometry: rigid transforms, voxel grids, input pyramids and registration metrics."""
