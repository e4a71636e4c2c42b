# Mapping configuration for replaying bags/sample_drive (replay_bag --config config/replay_sample.yaml).
# The node's defaults otherwise; two changes for this short drive (45 s, 376 m, a scan every 2.5 m):
loop:
  # Its revisits come 10-40 s after the first pass; the default (30 s) would skip most of them.
  min_time_gap: 5.0
keyframe:
  # Every second scan: halves the verification work on 2 cores and still samples each revisit.
  distance: 5.0
