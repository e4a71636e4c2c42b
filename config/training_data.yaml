# Split of the generated training data (predator-ros make-data).
# Seeds are disjoint; 'rural' and 'campus' appear in NO train/val sequence (unseen styles for test),
# 16-beam appears only in test.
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
  val:
    - {sequence: "06", seed: 1201, style: suburb, beams: 64, scans: 300}
  test:             # longer / wider-spaced drives so that each has guaranteed revisits (loop pairs)
    - {sequence: "07", seed: 1301, style: rural, beams: 64, scans: 500, scan_spacing: 2.0, revisits: 2}
    - {sequence: "08", seed: 1302, style: grid, beams: 16, scans: 500, revisits: 2}
    - {sequence: "09", seed: 1303, style: industrial, beams: 64, scans: 400, scan_spacing: 2.0, revisits: 3}
