"""Save and load the mapping state: keyframes, poses and accepted loop edges in a directory.

Layout (readable without this package):
  config.yaml        the MappingConfig used
  keyframes.json     every keyframe ever made: id, stamp, travelled, T_odom_base, T_map_base (4x4 lists),
                     cloud file (null once evicted), whether its record was still stored, metadata;
                     plus T_map_odom
  clouds/NNNNNN.npy  voxelised cloud of keyframe NNNNNN, float32 (N, 3), in its base frame
  loops.json         accepted loop edges: ids, stamps, T_target_source, covariance and quality signals
Encodings are not saved: they are a cache and are recomputed from the clouds when needed. Loading
restores the trajectory, clouds and loop edges in the saved odometry frame: keyframe ids stay
valid for pair requests, and new scans must continue that odometry frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from predator_ros.mapping.config import load_config, save_config
from predator_ros.mapping.events import LoopEvent

FORMAT_VERSION = 1
_LOOP_FIELDS = ("source_id", "target_id", "source_stamp", "target_stamp", "source_overlap", "target_overlap",
                "num_inliers", "inlier_ratio", "fitness", "rmse", "accepted", "reason", "external")


def snapshot(pipeline) -> dict:
    """What `write` saves, taken quickly (the caller holds the pipeline lock); clouds by reference."""
    buffer, T_map_base = pipeline.keyframes, pipeline.positions(full=True)
    stored = {keyframe.id: keyframe for keyframe in buffer.stored()}
    records = []
    for i in range(buffer.next_id):
        keyframe = stored.get(i)
        records.append({"id": i, "stamp": float(buffer.stamps[i]), "travelled": float(buffer.travelled[i]),
                        "T_odom_base": buffer.poses[i].tolist(), "T_map_base": T_map_base[i].tolist(),
                        "cloud": keyframe.points if keyframe is not None else None, "stored": keyframe is not None,
                        "metadata": keyframe.metadata if keyframe is not None else {}})
    loops = [{**{name: _plain(getattr(loop, name)) for name in _LOOP_FIELDS},
              "T_target_source": loop.T_target_source.tolist(), "covariance": loop.covariance.tolist()}
             for loop in pipeline.loops]
    return {"config": pipeline.config, "keyframes": records, "loops": loops,
            "T_map_odom": pipeline.T_map_odom().tolist()}


def write(state: dict, directory: Path) -> Path:
    """Write a snapshot; slow with many clouds, so it runs outside the pipeline lock."""
    (directory / "clouds").mkdir(parents=True, exist_ok=True)
    save_config(state["config"], directory / "config.yaml")
    records = []
    for record in state["keyframes"]:
        cloud = None
        if record["cloud"] is not None:
            cloud = f"clouds/{record['id']:06d}.npy"
            np.save(directory / cloud, record["cloud"].astype(np.float32))
        records.append({**record, "cloud": cloud})
    _write_json(directory / "keyframes.json", {"version": FORMAT_VERSION, "keyframes": records,
                                               "T_map_odom": state["T_map_odom"]})
    _write_json(directory / "loops.json", {"version": FORMAT_VERSION, "loops": state["loops"]})
    return directory


def load_pipeline(cls, directory: Path, verifier, encoder, config):
    """Rebuild a pipeline of class `cls` from a saved directory; the pose graph is re-optimised."""
    for name in ("keyframes.json", "loops.json"):
        if not (directory / name).is_file():
            raise FileNotFoundError(f"{directory} is not a saved mapping state: {name} is missing")
    config = config or load_config(directory / "config.yaml")
    pipeline = cls(config, verifier, encoder)
    keyframes = _read_json(directory / "keyframes.json")["keyframes"]
    for record in keyframes:
        points = np.load(directory / record["cloud"]).astype(float) if record["cloud"] else None
        keyframe, _ = pipeline.keyframes.add(record["stamp"], np.array(record["T_odom_base"]), points,
                                             record["metadata"], voxelise=False)
        if pipeline.pose_graph is not None:
            pipeline.pose_graph.add_keyframe(keyframe.id, keyframe.T_odom_base)
    pipeline.keyframes.evictions.clear()  # evictions replayed while loading are not news
    for loop in _read_json(directory / "loops.json")["loops"]:
        fields = {name: float("nan") if loop[name] is None else loop[name] for name in _LOOP_FIELDS}
        pipeline.add_loop(LoopEvent(**fields, T_target_source=np.array(loop["T_target_source"]),
                                    covariance=np.array(loop["covariance"])), optimize=False)
    pipeline.optimize()
    return pipeline


def _plain(value):
    """numpy scalars to JSON numbers; nan to null."""
    value = value.item() if isinstance(value, np.generic) else value
    return None if isinstance(value, float) and not np.isfinite(value) else value


def _write_json(path: Path, data: dict) -> None:
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(data, indent=1, default=str))
    temporary.replace(path)  # a crash mid-write leaves the previous file intact


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is corrupt: {error}") from error
