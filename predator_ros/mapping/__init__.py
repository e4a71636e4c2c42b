"""ROS-free loop-closure mapping: keyframes, loop candidates, acceptance, pose graph, odometry.

The ROS node and the offline replay both drive one LoopClosurePipeline: feed it scans (and
odometry), run verify_pending() on a worker, and publish the events it returns.
"""

from predator_ros.mapping.acceptance import LoopDecision, decide
from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import ConfigError, MappingConfig, ParameterSpec, parameter_specs, with_updates
from predator_ros.mapping.events import LoopEvent, PairOutcome, ScanEvents, VerificationResult, edge_score
from predator_ros.mapping.keyframes import Keyframe, KeyframeBuffer
from predator_ros.mapping.pipeline import Encoder, LoopClosurePipeline, Verifier

__all__ = [
    "Candidate",
    "ConfigError",
    "Encoder",
    "Keyframe",
    "KeyframeBuffer",
    "LoopClosurePipeline",
    "LoopDecision",
    "LoopEvent",
    "MappingConfig",
    "PairOutcome",
    "ParameterSpec",
    "ScanEvents",
    "VerificationResult",
    "Verifier",
    "decide",
    "edge_score",
    "parameter_specs",
    "with_updates",
]
