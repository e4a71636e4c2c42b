# Training of the shipped CPU-lean PREDATOR weights (predator-ros train --config this).
name: cpu_lean
model_preset: cpu_lean           # ModelConfig.cpu_lean(); overrides below are merged into it
model_overrides: {}
calibrate_scans: 24              # fresh run: neighbour limits from 24 training scans (frozen in checkpoints)
data_spec: config/training_data.yaml
data_root: null                  # null: the spec's root (runs/data/synthetic_kitti)
train_split: train
val_split: val
pair_origins: [mined, drive]     # with the extra 10-60 m pairs along the drive (low overlap)
bucket_weights: {"10-30": 0.35, "30-60": 0.35, ">60": 0.30}
augment:
  enabled: true
  max_yaw_deg: 180.0
  max_tilt_deg: 3.0
  jitter_sigma: 0.015
  scale_min: 0.95
  scale_max: 1.05
  max_points: 12000              # random subsample per cloud for CPU speed (64-beam scans ~19k voxels); 0 = all
optimizer:
  name: adam
  learning_rate: 0.001
  momentum: 0.9
  weight_decay: 1.0e-6
  lr_decay_per_epoch: 0.95
  warmup_steps: 50
  grad_clip: 10.0
validation:
  pairs: 48
  every_minutes: 30.0
epochs: 150
pairs_per_epoch: 500
checkpoint_minutes: 10.0
run_dir: runs/cpu_lean
export_path: runs/cpu_lean/best_model.pt
threads: 2
seed: 0
log_every: 10
