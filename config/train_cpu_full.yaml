# Stage 2, step 2 (issue 23, docs/TRAINING.md "Stage 2"): the whole network from the shipped weights,
# all three losses, drive-like relative yaws. The heads alone did not learn overlap with a frozen
# encoder (train_state/cpu_heads/); here the KPConv features may change too, at a lower rate.
name: cpu_full
model_preset: cpu_lean
init_weights: predator_ros/weights/predator_cpu_lean.pt
model_overrides:                 # the heads read decoder features that the circle loss (~40) shapes: weigh them up
  loss: {matchability_switch: -1.0, overlap_weight: 10.0, matchability_weight: 3.0}
data_spec: config/training_data.yaml
data_root: null
train_split: train
val_split: val
pair_origins: [mined, drive]
bucket_weights: {"10-30": 0.4, "30-60": 0.35, ">60": 0.25}
augment:
  enabled: true
  max_yaw_deg: 180.0
  relative_yaw_deg: 30.0         # one yaw for both clouds +-15 deg each: the drives' relative yaws (docs/TRAINING.md)
  max_tilt_deg: 3.0
  jitter_sigma: 0.015
  scale_min: 0.95
  scale_max: 1.05
  max_points: 12000
optimizer:
  name: adam
  learning_rate: 0.0002
  momentum: 0.9
  weight_decay: 1.0e-6
  lr_decay_per_epoch: 0.95
  warmup_steps: 50
  grad_clip: 10.0
validation:
  pairs: 48
  every_minutes: 20.0
epochs: 40
pairs_per_epoch: 500
checkpoint_minutes: 10.0
run_dir: runs/cpu_full
export_path: runs/cpu_full/best_model.pt
threads: 1
seed: 1
log_every: 10
