"""The PREDATOR network (Huang et al., CVPR 2021) in plain PyTorch; see docs/MODEL.md."""

from predator_ros.model.calibration import calibrate_neighbor_limits, with_neighbor_limits
from predator_ros.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from predator_ros.model.config import LossConfig, ModelConfig
from predator_ros.model.losses import PredatorLoss
from predator_ros.model.predator import Encoded, EncoderInputs, PairOutput, PredatorModel, SideOutput

__all__ = [
    "CheckpointError",
    "Encoded",
    "EncoderInputs",
    "LossConfig",
    "ModelConfig",
    "PairOutput",
    "PredatorLoss",
    "PredatorModel",
    "SideOutput",
    "calibrate_neighbor_limits",
    "load_checkpoint",
    "save_checkpoint",
    "with_neighbor_limits",
]
