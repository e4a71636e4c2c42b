# Stage 2, step 3 (issue 23, docs/TRAINING.md "Stage 2"): a curriculum for the overlap head. Fine-tuned on pairs
# along one drive, the network learned overlap (adapt: held-out AUC 0.65-0.73 -> 0.72-0.79) where the training
# set's revisit pairs (other directions, lateral offsets) taught it nothing in 3860 steps (train_cpu_full.yaml).
# Part A (steps 0-5739, sessions 17-19): the drive pairs alone (pair_origins: [drive], relative_yaw_deg: 10),
# validated on the whole val split (revisits included); it plateaued at AUC 0.69-0.70. Part B (from step 5739,
# session 20): this file, resumed from train_state/cpu_curriculum/last.pt with the revisit pairs back in.
name: cpu_curriculum
model_preset: cpu_lean
init_weights: predator_ros/weights/predator_cpu_lean.pt
model_overrides:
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
  relative_yaw_deg: 30.0         # revisits: a shared yaw plus a small relative one, as in train_cpu_full.yaml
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
  pair_origins: [mined, drive]
  every_minutes: 20.0
epochs: 40
pairs_per_epoch: 500
checkpoint_minutes: 10.0
run_dir: runs/cpu_curriculum
export_path: runs/cpu_curriculum/best_model.pt
threads: 1
seed: 1
log_every: 10
