# Held-out sequence 16 with one widening factor switched off: hdl64 at the default height instead of os64 at 2.0 m (docs/BENCHMARKS.md,
# 'Which factor costs most on 16'). Same seed, so the same drive; one file per variant (a spec's seeds are unique).
root: runs/data/ablation16
drive: {min_distance: 10.0, max_distance: 60.0, every: 2, per_scan: 2}
splits:
  test:
  - {sequence: '22', seed: 1304, style: campus, motion_distortion: true, dynamic_objects: 12,
    scans: 400, scan_spacing: 2.0, revisits: 2, beams: 64}
