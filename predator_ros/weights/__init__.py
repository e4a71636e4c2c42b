"""Shipped PREDATOR checkpoints (model-only, `torch.load(weights_only=True)`); see docs/MODEL_CARD.md."""
