"""Bag input of the replay: open any bag rosbags reads, find its topics, yield decoded messages.

rosbags' AnyReader reads rosbag2 (mcap, sqlite3) and ROS 1 bags. Topics are found by type when not
given: the PointCloud2 topic (one, or the busiest one whose name says points/velodyne/lidar/cloud),
the ground truth (an Odometry topic named ground_truth/groundtruth/gt, as /kitti/ground_truth) and
odometry (another Odometry topic). Clouds are decoded with messages.decode.scan_arrays (points and
per-point times), the node's own decoder. Everything that makes a bag unusable raises ReplayError with one line of text;
a fault in the middle of a bag raises it after the messages before it were yielded. A truncated MCAP
file (a killed recording) is read up to its last complete record, and the fault raised at its end.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predator_ros.bags.recovery import mcap_files, recover_mcap
from predator_ros.bags.typestore import kilted_typestore
from predator_ros.messages.decode import ConversionError, pose_to_matrix, scan_arrays, unused_time_field
from predator_ros.messages.stamps import time_to_seconds

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
_GROUND_TRUTH_NAME = re.compile(r"ground_?truth|(^|[/_])gt($|[/_])", re.IGNORECASE)
_POINTS_NAME = re.compile(r"points|velodyne|lidar|cloud|ouster|scan", re.IGNORECASE)


class ReplayError(Exception):
    """A bag (or option) the replay cannot use; str() is the one-line message for the user."""


class UsageError(ReplayError):
    """An option that cannot work (e.g. PREDATOR weights missing), rather than a bad bag."""


@dataclass
class Topics:
    points: str
    odometry: str | None  # None: odometry comes from elsewhere (ground truth with drift, or KISS-ICP)
    ground_truth: str | None
    fields: tuple[str, str, str]
    counts: dict[str, int]  # messages per topic of the whole bag
    types: dict[str, str]


@dataclass
class Message:
    """One input message in bag order; kind is 'scan', 'odometry' or 'ground_truth'."""

    kind: str
    stamp: float  # header stamp (s), exactly as the node computes it
    index: int  # n-th message of its topic
    raw: bytes  # serialised as in the bag (CDR for rosbag2, for republishing)
    cdr: bool
    frame_id: str = ""
    points: np.ndarray | None = None  # scan: (N, 3) finite points
    point_times: np.ndarray | None = None  # scan: (N,) firing times in s from the stamp, when it has them
    T: np.ndarray | None = None  # odometry / ground truth: pose of the child frame
    child_frame_id: str = ""
    problem: str = ""  # scan: why it cannot be used (points is None then)


def _describe(types: dict[str, str]) -> str:
    return ", ".join(f"{topic} ({msgtype})" for topic, msgtype in sorted(types.items())) or "none"


def _pick(wanted: str | None, types: dict[str, str], msgtype: str, what: str, option: str) -> str:
    """A given topic after checking it, or the one topic of `msgtype`, or the best-named one."""
    if wanted:
        if wanted not in types:
            raise ReplayError(f"{what} topic {wanted} is not in the bag; it has {_describe(types)}")
        if types[wanted] != msgtype:
            raise ReplayError(f"{what} topic {wanted} has type {types[wanted]}, expected {msgtype}")
        return wanted
    found = sorted(topic for topic, t in types.items() if t == msgtype)
    if not found:
        raise ReplayError(f"the bag has no {msgtype} topic for the {what}; it has {_describe(types)}")
    if len(found) > 1:
        named = [topic for topic in found if _POINTS_NAME.search(topic)]
        if len(named) != 1:
            raise ReplayError(f"the bag has several {msgtype} topics ({', '.join(found)}); choose one with {option}")
        return named[0]
    return found[0]


class BagInput:
    """An open bag with its topics resolved; iterate `messages()` once."""

    def __init__(
        self,
        path: Path,
        points: str | None = None,
        odometry: str | None = None,
        ground_truth: str | None = None,
        fields: tuple[str, str, str] = ("x", "y", "z"),
        use_odometry: bool = True,
        time_field: str = "none",
    ):
        """`time_field`: the scans' per-point time field, as scan.time_field (messages.decode.scan_arrays)."""
        from rosbags.highlevel import AnyReaderError

        self.path = Path(path)
        self.time_field = time_field
        self.unused_time_field = ""  # a known per-point time field the clouds carry while time_field is "none"
        self.truncated = ""  # the fault to report after the readable part of a truncated bag
        self._recovered: Path | None = None
        if not self.path.exists():
            raise ReplayError(f"bag {self.path} does not exist")
        try:
            self.reader = self._open([self.path])
        except (AnyReaderError, OSError, ValueError, KeyError) as error:
            problem = f"cannot open {self.path} as a bag (truncated, corrupt or not a bag?): {_first_line(error)}"
            self.reader = self._open_recovered(problem)
        try:
            self.topics = self._resolve(points, odometry, ground_truth, fields, use_odometry)
        except ReplayError:
            self.close()
            raise

    @staticmethod
    def _open(paths: list[Path]):
        from rosbags.highlevel import AnyReader

        reader = AnyReader(paths, default_typestore=kilted_typestore())
        reader.open()
        return reader

    def _open_recovered(self, problem: str):
        """The MCAP files of a directory without metadata.yaml, else the complete part of a truncated MCAP
        bag, or ReplayError(problem) when there is none."""
        from rosbags.highlevel import AnyReaderError

        files = mcap_files(self.path)
        if not files:
            raise ReplayError(problem)
        if self.path.is_dir():  # a rosbag2 directory without metadata.yaml: its files may well be complete
            try:
                return self._open(files)
            except (AnyReaderError, OSError, ValueError, KeyError):
                pass
        self._recovered = Path(tempfile.mkdtemp(prefix="replay_recovered_"))
        files, kept, total = recover_mcap(self.path, self._recovered)
        try:
            if not files:
                raise ReplayError(problem)
            reader = self._open(files)
        except (AnyReaderError, OSError, ValueError, KeyError):
            self.close()
            raise ReplayError(problem) from None
        lost = total - kept  # the unfinished record and the missing summary; may round to 0.0 MB
        self.truncated = (
            f"bag {self.path} is truncated (recording interrupted?): replayed its first {kept / 1e6:.1f} "
            f"of {total / 1e6:.1f} MB, up to the last complete record; the "
            + (f"{lost / 1e6:.1f} MB" if lost >= 100_000 else f"{lost} bytes")
            + " after it are unreadable"
        )
        return reader

    def _resolve(self, points, odometry, ground_truth, fields, use_odometry) -> Topics:
        connections = self.reader.connections
        types = {c.topic: c.msgtype for c in connections}
        counts: dict[str, int] = {}
        for c in connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        if not connections or sum(counts.values()) == 0:
            raise ReplayError(
                f"{self.truncated}, and no message is complete before the cut"
                if self.truncated
                else f"bag {self.path} is empty: it has no messages"
            )
        points = _pick(points, types, POINTCLOUD2, "point cloud", "--topic")
        if counts[points] == 0:
            raise ReplayError(f"point cloud topic {points} has no messages")
        odometry_topics = sorted(t for t, m in types.items() if m == ODOMETRY)
        if ground_truth is None:
            named = [t for t in odometry_topics if _GROUND_TRUTH_NAME.search(t) and t != odometry]
            ground_truth = named[0] if len(named) == 1 else None
        elif ground_truth:
            ground_truth = _pick(ground_truth, types, ODOMETRY, "ground truth", "--ground-truth-topic")
        if use_odometry and odometry is None:
            others = [t for t in odometry_topics if t != ground_truth]
            if len(others) > 1:
                raise ReplayError(
                    f"the bag has several odometry topics ({', '.join(others)}); choose one with --odometry-topic"
                )
            odometry = others[0] if others else None
        elif use_odometry and odometry:
            odometry = _pick(odometry, types, ODOMETRY, "odometry", "--odometry-topic")
        return Topics(points, odometry if use_odometry else None, ground_truth or None, tuple(fields), counts, types)

    @property
    def scan_count(self) -> int:
        return self.topics.counts[self.topics.points]

    def messages(self) -> Iterator[Message]:
        """Decoded inputs in bag (log-time) order; raises ReplayError at the first unreadable message."""
        t = self.topics
        kinds = {t.points: "scan", t.odometry: "odometry", t.ground_truth: "ground_truth"}
        connections = [c for c in self.reader.connections if c.topic in kinds]
        indices = dict.fromkeys(kinds, 0)
        read, where = 0, "at the start"
        iterator = self.reader.messages(connections=connections)
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                if self.truncated:
                    raise ReplayError(self.truncated) from None
                return
            except Exception as error:  # noqa: BLE001 - rosbags raises many types on corrupt data
                raise ReplayError(
                    f"bag {self.path} is corrupt after {read} messages ({where}): {_first_line(error)}"
                ) from None
            connection, _, raw = item
            kind = kinds[connection.topic]
            try:
                msg = self.reader.deserialize(raw, connection.msgtype)
                stamp = time_to_seconds(msg.header.stamp)
            except Exception as error:  # noqa: BLE001
                raise ReplayError(
                    f"cannot decode message {indices[connection.topic]} of {connection.topic} "
                    f"({connection.msgtype}): {_first_line(error)}"
                ) from None
            message = Message(kind, stamp, indices[connection.topic], bytes(raw), self.reader.is2, msg.header.frame_id)
            indices[connection.topic] += 1
            read += 1
            where = f"last good message at t={stamp:.3f} s on {connection.topic}"
            if kind == "scan":
                try:
                    message.points, message.point_times = scan_arrays(msg, stamp, self.time_field, t.fields)
                    self.unused_time_field = self.unused_time_field or unused_time_field(msg, self.time_field) or ""
                except ConversionError as error:
                    message.problem = str(error)
            else:
                try:
                    message.T, message.child_frame_id = pose_to_matrix(msg.pose.pose), msg.child_frame_id
                except ConversionError as error:
                    raise ReplayError(f"bad pose in message {message.index} of {connection.topic}: {error}") from None
            yield message

    def close(self) -> None:
        reader = getattr(self, "reader", None)
        if reader is not None and reader.stack is not None:
            reader.close()
        if self._recovered is not None:
            shutil.rmtree(self._recovered, ignore_errors=True)
            self._recovered = None


def _first_line(error: BaseException) -> str:
    text = str(error).strip() or type(error).__name__
    return text.splitlines()[0]
