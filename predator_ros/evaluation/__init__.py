"""ROS-free evaluation of loop-closure runs: ground-truth revisits, precision/recall, transform errors,
ATE, the comparison of verification methods on the same candidates, summary tables and plots.

The replay (predator_ros/ros/replay*.py) reduces a run to KeyframeSet + LoopRecords and calls
`evaluate`; nothing here reads bags or imports ROS.
"""

from predator_ros.evaluation.compare import ComparedMethod, Comparison
from predator_ros.evaluation.loops import MIN_REVISIT_OVERLAP, ground_truth_revisits, method_metrics
from predator_ros.evaluation.records import KeyframeSet, LoopRecord, edge_score
from predator_ros.evaluation.summary import Evaluation, evaluate, jsonable, table, write_json
from predator_ros.evaluation.trajectory import Drift, DriftingOdometry, Trajectory, align_rigid, ate_rmse

__all__ = [
    "ComparedMethod",
    "Comparison",
    "Drift",
    "DriftingOdometry",
    "Evaluation",
    "KeyframeSet",
    "LoopRecord",
    "MIN_REVISIT_OVERLAP",
    "Trajectory",
    "align_rigid",
    "ate_rmse",
    "edge_score",
    "evaluate",
    "ground_truth_revisits",
    "jsonable",
    "method_metrics",
    "table",
    "write_json",
]
