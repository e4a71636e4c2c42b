# Split of the generated training data (predator-ros make-data).
# Seeds are disjoint; 'rural' and 'campus' appear in NO train/val sequence (unseen styles for test),
# 16-beam and os64 appear only in test.
# 10-15 and 16 widen the generator (docs/DATA.md): LiDAR preset by name (`lidar`), mounting height
# (`sensor_height`, m), `range_noise` (m), `motion_distortion` (scan swept over 0.1 s while driving),
# `dynamic_objects` (moving cars and pedestrians) and `clutter_scale` (furniture, trees, parked cars).
# All are off by default, so 00-09 are the same files as before the options existed.
root: runs/data/synthetic_kitti
voxel_size: 0.3          # cache voxel, = model V
max_range: 60.0          # cache crop, = model range crop
min_overlap: 0.1         # pairs below 10 % overlap are dropped
train_kitti_stride: 2    # training 10 m pairs start every 2 scans (val/test: disjoint protocol)
refine_ground_truth: false   # synthetic GT is exact; true for real KITTI
drive:                   # extra low-overlap pairs along the drive (10 m pairs are mostly > 60 %)
  min_distance: 10.0
  max_distance: 60.0
  every: 2
  per_scan: 2
splits:
  train:
    - {sequence: "00", seed: 1101, style: grid, beams: 64, scans: 500}
    - {sequence: "01", seed: 1102, style: suburb, beams: 64, scans: 500}
    - {sequence: "02", seed: 1103, style: industrial, beams: 64, scans: 500}
    - {sequence: "03", seed: 1104, style: grid, beams: 32, scans: 500}
    - {sequence: "04", seed: 1105, style: suburb, beams: 32, scans: 500}
    - {sequence: "05", seed: 1106, style: industrial, beams: 32, scans: 500}
    # widened (revisits and spacing chosen so that each drive has loop pairs: 30 s and 50 m between passes)
    - {sequence: "10", seed: 1111, style: grid, lidar: os128, sensor_height: 1.9, motion_distortion: true,
       dynamic_objects: 15, clutter_scale: 1.5, scans: 400, revisits: 2}
    - {sequence: "11", seed: 1112, style: suburb, lidar: pandar40, sensor_height: 1.5, motion_distortion: true,
       dynamic_objects: 8, clutter_scale: 2.0, scans: 400, scan_spacing: 1.5, revisits: 2}
    - {sequence: "12", seed: 1113, style: industrial, beams: 64, sensor_height: 2.2, motion_distortion: true,
       dynamic_objects: 10, clutter_scale: 0.5, scans: 400, revisits: 1}
    - {sequence: "13", seed: 1114, style: grid, beams: 32, sensor_height: 1.4, range_noise: 0.04,
       dynamic_objects: 20, clutter_scale: 0.7, scans: 400, revisits: 2}
    - {sequence: "14", seed: 1115, style: suburb, lidar: os128, sensor_height: 2.1, motion_distortion: true,
       dynamic_objects: 5, clutter_scale: 0.6, scans: 400, scan_spacing: 1.5, revisits: 2}
    - {sequence: "15", seed: 1116, style: industrial, lidar: pandar40, sensor_height: 1.8, motion_distortion: true,
       dynamic_objects: 12, clutter_scale: 1.8, scans: 400, scan_spacing: 1.5, revisits: 2}
  val:
    - {sequence: "06", seed: 1201, style: suburb, beams: 64, scans: 300}
    # widened, so that model selection sees sensor and scene shift (06 alone saturates at recall 1.0)
    - {sequence: "17", seed: 1202, style: industrial, lidar: pandar40, sensor_height: 1.9, motion_distortion: true,
       dynamic_objects: 10, clutter_scale: 1.2, scans: 300, scan_spacing: 2.0, revisits: 2}
  test:             # longer / wider-spaced drives so that each has guaranteed revisits (loop pairs)
    - {sequence: "07", seed: 1301, style: rural, beams: 64, scans: 500, scan_spacing: 2.0, revisits: 2}
    - {sequence: "08", seed: 1302, style: grid, beams: 16, scans: 500, revisits: 2}
    - {sequence: "09", seed: 1303, style: industrial, beams: 64, scans: 400, scan_spacing: 2.0, revisits: 3}
    # generator shift: unseen style and LiDAR, all widened options on (benchmarks keep 07-09 by default)
    - {sequence: "16", seed: 1304, style: campus, lidar: os64, sensor_height: 2.0, motion_distortion: true,
       dynamic_objects: 12, scans: 400, scan_spacing: 2.0, revisits: 2}
