"""`replay_bag --fast`: drive the mapping core straight from the bag, deterministically, without DDS.

Messages are fed in bag order exactly as the node takes them (scans to process_scan, odometry to
add_odometry, with the node's decoders and stamps), and after every message the pending candidates
are verified at once, in order: the node verifies on a worker thread meanwhile, so a replay matches
the node fed in real time whenever the node keeps up. Outputs go to the output bag as the node
would publish them: loop closures, overlap clouds and markers per verified pair, /tf per scan, path
and keyframes at most every publish_period_s of bag time, stats every report_period_s (the node's
defaults, NODE_DEFAULTS).
"""

from __future__ import annotations

import heapq
import re
from collections import Counter, deque

import numpy as np

from predator_ros.bags.reader import BagInput, Message
from predator_ros.bags.typestore import BAG_MESSAGES as messages
from predator_ros.bags.typestore import as_published
from predator_ros.bags.writer import OutputBag
from predator_ros.evaluation import DriftingOdometry, LoopRecord, Trajectory
from predator_ros.mapping import LoopClosurePipeline, LoopEvent, ScanEvents
from predator_ros.messages.display import REJECTED_EDGES_SHOWN, overlap_columns
from predator_ros.messages.stamps import output_nanoseconds as ns
from predator_ros.node_settings import NodeSettings

NODE_DEFAULTS = NodeSettings()  # output periods and TF tolerance as the node's defaults
PAIRS_KEPT = 20  # lowest-overlap accepted pairs whose clouds are kept for the overlap plot


class FastReplay:
    def __init__(
        self,
        bag: BagInput,
        pipeline: LoopClosurePipeline,
        method: str,
        outputs: OutputBag | None,
        drift: DriftingOdometry | None = None,
        frames: tuple[str, str] = ("map", "odom"),
        own_frame: bool = False,
    ):
        """`own_frame`: odometry derived from ground truth starts at identity (a new session of a
        multi-session map must not inherit the ground-truth frame); `T_ground_truth_odom` then says where."""
        self.bag, self.pipeline, self.method, self.outputs, self.drift = bag, pipeline, method, outputs, drift
        self.own_frame = own_frame
        self.T_ground_truth_odom = None if drift is None else np.eye(4)
        self.map_frame, self.odom_frame = frames
        self.ground_truth = Trajectory()
        self.loops: list[LoopRecord] = []
        self.pairs: list[tuple[float, int, np.ndarray]] = []  # max-heap by -score of kept accepted pairs
        self.skipped: Counter[str] = Counter()  # unusable clouds, by problem
        self.stage_totals: Counter[str] = Counter()  # registration seconds per stage, primary method
        self.scans_read = 0
        self.base_frame = ""
        self._rejected: deque = deque(maxlen=REJECTED_EDGES_SHOWN)
        self._changed, self._last_publish, self._last_report, self._now = False, -np.inf, -np.inf, 0.0

    def run(self, progress=None) -> None:
        """Replay every message; a ReplayError from a faulty bag propagates after what came before it."""
        for message in self.bag.messages():
            self._now = max(self._now, message.stamp)
            if message.kind == "scan":
                self._scan(message)
                if progress is not None:
                    progress.update(1)
                    progress.set_postfix(self.pipeline.stats.progress(), refresh=False)
            elif message.kind == "odometry":
                self._handle(self.pipeline.add_odometry(message.stamp, message.T))
            else:
                self.ground_truth.add(message.stamp, message.T)
                if self.drift is not None:
                    T_odom = self.drift.step(message.T)
                    if self.own_frame and len(self.ground_truth) == 1:  # the first pose: the frame's origin
                        self.T_ground_truth_odom = T_odom
                    T_odom = as_published(np.linalg.solve(self.T_ground_truth_odom, T_odom))
                    self._handle(self.pipeline.add_odometry(message.stamp, T_odom))
            self._verify()
            self._publish_periodic()

    def finish(self) -> None:
        """Verify what is left, optimise the graph once more, and write the final state."""
        self._verify()
        self.pipeline.optimize()
        self._changed = True
        self._publish_periodic(force=True)

    def _scan(self, message: Message) -> None:
        self.scans_read += 1
        if message.points is None or len(message.points) == 0:
            self.skipped[re.split("[:;]", message.problem)[0] if message.problem else "no finite points"] += 1
            return
        self.base_frame = self.base_frame or message.frame_id
        self._handle(self.pipeline.process_scan(message.stamp, message.points, None, message.point_times))
        if self.outputs is not None:
            self.outputs.write(
                "tf",
                ns(message.stamp),
                messages.map_to_odom(
                    self.pipeline.T_map_odom(),
                    ns(message.stamp + NODE_DEFAULTS.transform_tolerance),
                    self.map_frame,
                    self.odom_frame,
                ),
            )

    def _handle(self, events: ScanEvents) -> None:
        self._changed |= bool(events.keyframes)

    def _verify(self) -> None:
        for event in self.pipeline.verify_pending():
            self._on_event(event)

    def _on_event(self, event: LoopEvent) -> None:
        record = LoopRecord.from_event(event, self.method)
        if event.revoked:  # an earlier loop the pose graph rejected: its record now says so
            for index, earlier in enumerate(self.loops):
                if earlier.pair == record.pair and earlier.accepted:
                    record.time_s, self.loops[index] = earlier.time_s, record
        else:
            self.loops.append(record)
            self.stage_totals.update(event.timings)
        columns = overlap_columns(event)
        if event.accepted:
            self._changed = True
            if columns is not None:
                self._keep_pair(record.edge_score, columns)
        else:
            self._rejected.append((event.source_id, event.target_id, record.edge_score))
        if self.outputs is None:
            return
        stamp = ns(self._now)
        self.outputs.write("loop_closures", stamp, messages.loop_closure(event, stamp, self.odom_frame))
        if columns is not None:
            self.outputs.write("overlap_cloud", stamp, messages.overlap_cloud(event, self.base_frame))
        self._markers(stamp)

    def _keep_pair(self, score: float, columns: np.ndarray) -> None:
        """Keep the clouds of the PAIRS_KEPT accepted pairs of lowest score (for the overlap plot)."""
        item = (-score if np.isfinite(score) else -np.inf, len(self.loops), columns.astype(np.float32))
        if len(self.pairs) < PAIRS_KEPT:
            heapq.heappush(self.pairs, item)
        elif item[0] > self.pairs[0][0]:
            heapq.heapreplace(self.pairs, item)

    def kept_pairs(self) -> dict[tuple[int, int], np.ndarray]:
        """{(source id, target id): (N, 6) OVERLAP_FIELDS columns} of the kept accepted pairs."""
        return {self.loops[index - 1].pair: columns for _, index, columns in self.pairs}

    def _markers(self, stamp: int) -> None:
        accepted = [(loop.source_id, loop.target_id, loop.edge_score) for loop in self.pipeline.loops]
        self.outputs.write(
            "loop_markers",
            stamp,
            messages.loop_markers(accepted, list(self._rejected), self.pipeline.positions(), stamp, self.map_frame),
        )

    def _publish_periodic(self, force: bool = False) -> None:
        if self.outputs is None:
            return
        stamp = ns(self._now)
        if self._changed and (force or self._now - self._last_publish >= NODE_DEFAULTS.publish_period_s):
            self._changed, self._last_publish = False, self._now
            stamps, T_map_base = self.pipeline.path()
            self.outputs.write("keyframes", stamp, messages.keyframe_poses(T_map_base, stamp, self.map_frame))
            self.outputs.write("path", stamp, messages.path(stamps, T_map_base, stamp, self.map_frame))
            self._markers(stamp)
        if force or self._now - self._last_report >= NODE_DEFAULTS.report_period_s:
            self._last_report = self._now
            self.outputs.write(
                "stats",
                stamp,
                messages.stats({**self.pipeline.stats.as_dict(), "replay": {"clouds_skipped": dict(self.skipped)}}),
            )
