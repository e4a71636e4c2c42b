"""`predator-ros adapt`: fine-tuning PREDATOR on a user's own drives without ground truth.

Above training/ and replay/: it reads drives as the replay does, labels pairs by ICP from the odometry
prior (`pseudo_labels.py`), and fine-tunes with the trainer, judged on held-out stretches (`fine_tune.py`).
"""
