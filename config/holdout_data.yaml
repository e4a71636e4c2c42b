# Two fresh held-out drives (docs/BENCHMARKS.md, "Two fresh held-out drives"): in no split of training_data.yaml,
# used for no choice of a setting; unseen styles with sensors no drive of that style had, scans taken at one instant.
# predator-ros make-data --spec config/holdout_data.yaml --splits test --jobs 2
root: runs/data/holdout_pairs
voxel_size: 0.3
max_range: 60.0
min_overlap: 0.1
train_kitti_stride: 2
refine_ground_truth: false
drive:
  min_distance: 10.0
  max_distance: 60.0
  every: 2
  per_scan: 2
splits:
  train: []
  val: []
  test:
    - {sequence: "40", seed: 4401, style: campus, lidar: hdl64, dynamic_objects: 10, clutter_scale: 1.3, scans: 400, scan_spacing: 1.5, revisits: 2}
    - {sequence: "41", seed: 4405, style: rural, lidar: os128, sensor_height: 1.6, dynamic_objects: 5, scans: 500, scan_spacing: 2.0, revisits: 2}
