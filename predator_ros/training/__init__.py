"""Training of the PREDATOR network on generated KITTI-format sequences; see docs/TRAINING.md."""
