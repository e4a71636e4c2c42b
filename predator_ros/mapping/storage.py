"""Save and load the mapping state: keyframes, poses and accepted loop edges in a directory, crash-safe.

Layout (readable without this package):
  manifest.json           format, version, generation, and every file of the state with its SHA-256:
                          "config", "keyframes", "loops" name the files of this generation
  config.G.yaml           the MappingConfig used (G: the generation, one more per save)
  keyframes.G.json        every keyframe ever made: id, stamp, travelled, T_odom_base, T_map_base and the
                          pose-graph edge from the previous keyframe T_previous_base (4x4 lists, null: none)
                          and whether scan matching measured it, edge_matched (absent: false),
                          cloud file (null once evicted), whether its record was still stored, metadata;
                          and, when the replay that saved it had ground truth, T_world_base (the keyframe's
                          ground-truth pose, null where unknown; absent: none known), so a later session can be
                          judged against it; plus T_map_odom and sessions (the first keyframe id of each drive,
                          each in its own odometry frame: a merged multi-session map; [0] when absent)
  loops.G.json            accepted loop edges: ids, stamps, T_target_source, covariance and quality signals
  clouds/NNNNNN.H.npy     voxelised cloud of keyframe NNNNNN, float32 (N, 3), in its base frame; H: the start
                          of its SHA-256, so a file never changes once written
A save writes only what is new (the clouds of new keyframes, and the three small files), each to a temporary
name, fsyncs and renames it, and then replaces manifest.json the same way: that rename is the commit. A crash
at any instant leaves the previous manifest and every file it names intact, so a load gives the old state or
the new one, never a mix; files no manifest names any more are removed after the commit. Loading checks
every file against the manifest and refuses, naming the file, anything missing, damaged or of another version.

Encodings are not saved: they are a cache and are recomputed from the clouds when needed. Loading restores
the trajectory, clouds and loop edges in the saved odometry frame: keyframe ids stay valid for pair requests,
and new scans must continue that odometry frame.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np
import yaml

from predator_ros.mapping.config import ConfigError, MappingConfig
from predator_ros.mapping.events import LoopEvent

FORMAT = "predator_ros.mapping"
FORMAT_VERSION = 2
MANIFEST = "manifest.json"
_LOOP_FIELDS = (
    "source_id",
    "target_id",
    "source_stamp",
    "target_stamp",
    "source_overlap",
    "target_overlap",
    "num_inliers",
    "inlier_ratio",
    "fitness",
    "rmse",
    "accepted",
    "reason",
    "external",
)


class StateError(ValueError):
    """A saved state that cannot be loaded; the text names the file and what is wrong with it."""


def snapshot(pipeline) -> dict:
    """What `write` saves, taken quickly (the caller holds the pipeline lock); clouds by reference."""
    buffer, T_map_base = pipeline.keyframes, pipeline.positions(full=True)
    stored = {keyframe.id: keyframe for keyframe in buffer.stored()}
    graph = pipeline.pose_graph
    edges = [graph.edge(i) if graph is not None else None for i in range(buffer.next_id)]
    matched = [graph is not None and graph.edge_matched(i) for i in range(buffer.next_id)]
    records = []
    for i in range(buffer.next_id):
        keyframe = stored.get(i)
        records.append(
            {
                "id": i,
                "stamp": float(buffer.stamps[i]),
                "travelled": float(buffer.travelled[i]),
                "T_odom_base": buffer.poses[i].tolist(),
                "T_map_base": T_map_base[i].tolist(),
                "T_previous_base": None if edges[i] is None else edges[i].tolist(),
                "edge_matched": matched[i],
                "cloud": keyframe.points if keyframe is not None else None,
                "stored": keyframe is not None,
                "metadata": keyframe.metadata if keyframe is not None else {},
            }
        )
    loops = [
        {
            **{name: _plain(getattr(loop, name)) for name in _LOOP_FIELDS},
            "T_target_source": loop.T_target_source.tolist(),
            "covariance": loop.covariance.tolist(),
        }
        for loop in pipeline.loops
    ]
    return {
        "config": pipeline.config,
        "keyframes": records,
        "loops": loops,
        "T_map_odom": pipeline.T_map_odom().tolist(),
        "sessions": list(pipeline.session_starts),
    }


def write(state: dict, directory: Path, T_world_base: np.ndarray | None = None) -> Path:
    """Write a snapshot as the next generation of `directory`; slow with many new clouds, so it runs outside
    the pipeline lock. `T_world_base`: ground truth per keyframe id (N, 4, 4), NaN where unknown, to keep with
    the map (see load_ground_truth). Raises OSError (or StateError when the directory holds a damaged manifest)."""
    (directory / "clouds").mkdir(parents=True, exist_ok=True)
    previous = _read_manifest(directory) if (directory / MANIFEST).exists() else None
    generation = previous["generation"] + 1 if previous else 1
    files: dict[str, str] = {}  # relative path -> sha256 of everything the new manifest names
    records = []
    for record in state["keyframes"]:
        cloud = None
        if record["cloud"] is not None:
            buffer = io.BytesIO()
            np.save(buffer, record["cloud"].astype(np.float32))
            data = buffer.getvalue()
            digest = hashlib.sha256(data).hexdigest()
            cloud = f"clouds/{record['id']:06d}.{digest[:16]}.npy"
            if not (previous and previous["files"].get(cloud) == digest):  # unchanged clouds stay as they are
                _write_durably(directory / cloud, data)
            files[cloud] = digest
        records.append({**record, "cloud": cloud})
        if T_world_base is not None:
            truth = T_world_base[record["id"]] if record["id"] < len(T_world_base) else None
            records[-1]["T_world_base"] = truth.tolist() if truth is not None and np.isfinite(truth).all() else None
    names = {
        "config": f"config.{generation}.yaml",
        "keyframes": f"keyframes.{generation}.json",
        "loops": f"loops.{generation}.json",
    }
    contents = {
        "config": yaml.safe_dump(state["config"].to_dict(), sort_keys=False).encode(),
        "keyframes": _json(
            {"keyframes": records, "T_map_odom": state["T_map_odom"], "sessions": state.get("sessions", [0])}
        ),
        "loops": _json({"loops": state["loops"]}),
    }
    for part, name in names.items():
        files[name] = _write_durably(directory / name, contents[part])
    _fsync_directory(directory / "clouds")
    manifest = {"format": FORMAT, "version": FORMAT_VERSION, "generation": generation, **names, "files": files}
    _write_durably(directory / MANIFEST, _json(manifest))
    _fsync_directory(directory)  # the commit
    _remove_unnamed(directory, set(files))
    return directory


def load_pipeline(cls, directory: Path, config: MappingConfig | None, arguments: dict):
    """Rebuild a pipeline `cls(config, **arguments)` from a saved directory (with the saved config when `config`
    is None); the pose graph is re-optimised.
    Raises FileNotFoundError when `directory` holds no saved state, StateError when it is damaged."""
    if not (directory / MANIFEST).is_file():
        raise FileNotFoundError(f"{directory} is not a saved mapping state: {MANIFEST} is missing")
    manifest = _read_manifest(directory)
    if config is None:
        try:
            config = MappingConfig.from_dict(yaml.safe_load(_verified(directory, manifest, manifest["config"])))
        except (yaml.YAMLError, ConfigError) as error:
            raise StateError(f"{directory / manifest['config']}: {error}") from None
    pipeline = cls(config, **arguments)
    keyframes = _parsed(directory, manifest, manifest["keyframes"], "keyframes")
    sessions = set(_parsed(directory, manifest, manifest["keyframes"], "sessions", default=[0])) - {0}
    for record in keyframes:
        if record["id"] in sessions:  # a merged map: this keyframe begins another drive
            pipeline.start_session()
        points = _cloud(directory, manifest, record["cloud"]) if record["cloud"] else None
        keyframe, _ = pipeline.keyframes.add(
            record["stamp"], np.array(record["T_odom_base"]), points, record["metadata"], voxelise=False
        )
        if pipeline.pose_graph is not None:
            edge = record.get("T_previous_base")  # absent in older saves: the odometry motion
            pipeline.pose_graph.add_keyframe(
                keyframe.id,
                keyframe.T_odom_base,
                None if edge is None else np.array(edge),
                record.get("edge_matched", False),  # absent in older saves: the odometry's noise
            )
    pipeline.keyframes.evictions.clear()  # evictions replayed while loading are not news
    for loop in _parsed(directory, manifest, manifest["loops"], "loops"):
        fields = {name: float("nan") if loop[name] is None else loop[name] for name in _LOOP_FIELDS}
        pipeline.add_loop(
            LoopEvent(
                **fields, T_target_source=np.array(loop["T_target_source"]), covariance=np.array(loop["covariance"])
            ),
            optimize=False,
        )
    pipeline.optimize()
    return pipeline


def load_ground_truth(directory: Path) -> np.ndarray:
    """The ground truth saved with a map: T_world_base (N, 4, 4) per keyframe id, NaN where none was saved.
    Raises FileNotFoundError or StateError as load_pipeline."""
    if not (directory / MANIFEST).is_file():
        raise FileNotFoundError(f"{directory} is not a saved mapping state: {MANIFEST} is missing")
    manifest = _read_manifest(directory)
    records = _parsed(directory, manifest, manifest["keyframes"], "keyframes")
    T_world_base = np.full((len(records), 4, 4), np.nan)
    for record in records:
        if record.get("T_world_base") is not None:
            T_world_base[record["id"]] = record["T_world_base"]
    return T_world_base


def _read_manifest(directory: Path) -> dict:
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_bytes())
    except (OSError, ValueError) as error:
        raise StateError(f"{path} is damaged: {error}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise StateError(f"{path} is not a {FORMAT} manifest")
    if manifest.get("version") != FORMAT_VERSION:
        raise StateError(
            f"{path}: format version {manifest.get('version')!r} is not supported (this version reads {FORMAT_VERSION})"
        )
    if (
        not all(isinstance(manifest.get(key), str) for key in ("config", "keyframes", "loops"))
        or not isinstance(manifest.get("files"), dict)
        or not isinstance(manifest.get("generation"), int)
    ):
        raise StateError(f"{path} is incomplete: it must name config, keyframes, loops, generation and files")
    return manifest


def _verified(directory: Path, manifest: dict, name: str) -> bytes:
    """The bytes of a file the manifest names, after checking them against its checksum."""
    path = directory / name
    if name not in manifest["files"]:
        raise StateError(f"{path} is not listed in {directory / MANIFEST}")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise StateError(f"{path} cannot be read: {error.strerror or error}") from None
    if hashlib.sha256(data).hexdigest() != manifest["files"][name]:
        raise StateError(f"{path} is damaged: its checksum does not match {MANIFEST} ({len(data)} bytes)")
    return data


def _parsed(directory: Path, manifest: dict, name: str, key: str, default=None) -> list:
    try:
        data = json.loads(_verified(directory, manifest, name))
        return data[key] if default is None else data.get(key, default)
    except (ValueError, KeyError, TypeError) as error:
        raise StateError(f"{directory / name} is damaged: {error!r}") from None


def _cloud(directory: Path, manifest: dict, name: str) -> np.ndarray:
    try:
        points = np.load(io.BytesIO(_verified(directory, manifest, name)), allow_pickle=False)
    except (ValueError, EOFError) as error:
        raise StateError(f"{directory / name} is damaged: {error}") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise StateError(f"{directory / name} is not an (N, 3) cloud: shape {points.shape}")
    return points.astype(float)


def _write_durably(path: Path, data: bytes) -> str:
    """Write `data` to `path` through a temporary file, fsynced before the rename; returns its sha256."""
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())
    temporary.replace(path)
    return hashlib.sha256(data).hexdigest()


def _fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _remove_unnamed(directory: Path, named: set[str]) -> None:
    """Remove what an older generation or an interrupted save left: files of ours the manifest does not name."""
    patterns = ("config.*.yaml", "keyframes.*.json", "loops.*.json", ".*.tmp", "clouds/*.npy", "clouds/.*.tmp")
    for pattern in patterns:
        for path in directory.glob(pattern):
            if path.relative_to(directory).as_posix() not in named:
                path.unlink(missing_ok=True)


def _json(data: dict) -> bytes:
    return json.dumps(data, indent=1, default=str).encode()


def _plain(value):
    """numpy scalars to JSON numbers; nan to null."""
    value = value.item() if isinstance(value, np.generic) else value
    return None if isinstance(value, float) and not np.isfinite(value) else value
