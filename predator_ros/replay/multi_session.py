"""Multi-session replay: `--prior-map DIR` and `--save-map DIR` of `replay_bag --fast`.

--prior-map DIR  the map saved in DIR (by --save-map or the node's ~/save_keyframes) is loaded as session 0
                 and the bag is driven as a new session in its own odometry frame (odometry derived from
                 ground truth is re-based to start at identity, so nothing of the bag's frame is known). The
                 pose graph holds both, free between them until an inter-session loop (found by place
                 recognition, verified prior-free) ties them.
--save-map DIR   writes the session's map, loadable by the node's `load_directory` and by --prior-map; with
                 --prior-map the merged map (default <out>/merged_map when --save-map is not given).

Ground truth: --save-map stores each keyframe's ground-truth pose with the map when the bag has one, and the
merged map keeps every session's. Each session is judged against its own: the new one against the bag's, by its
own stamps, the earlier ones against what their map stored (evaluation/sessions.py); keyframes are never
matched to another session's ground truth by stamp (drives recorded from the same epoch share stamps).

Besides the usual outputs, with --prior-map: summary.json `prior_map` {directory, sessions (first keyframe
id of each), T_map_odom (4x4: the new session's odometry frame in the prior map's frame, null if not
found), T_ground_truth_odom (the new session's odometry frame in the bag's ground-truth frame, null without
ground truth), inter_session_loops {accepted, rejected} (with the ground-truth check of each loop when both
sessions have ground truth), evaluation (SessionsEvaluation.as_dict: inter-session metrics per method, ATE
per session and of the merged map, T_map_odom error), merged_map, trajectories, plot}; summary.json's
`loops`, `methods` and `evaluation` hold the loops within the new session only;
trajectory_session<N>.txt (TUM: stamp x y z qx qy qz qw, every keyframe of session N in the common frame);
sessions.png (both sessions before and after the merge).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from predator_ros.bags.reader import UsageError
from predator_ros.evaluation import KeyframeSet, LoopRecord, Trajectory, plots
from predator_ros.evaluation.sessions import evaluate_sessions
from predator_ros.mapping import LoopClosurePipeline
from predator_ros.mapping.storage import StateError, load_ground_truth

SESSION_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown")


def load_prior_map(
    directory: Path, config, verifier, encoder, prior_verifier
) -> tuple[LoopClosurePipeline, np.ndarray, np.ndarray]:
    """The saved map as session 0 with a new session begun; the map's keyframe poses as loaded (the "before"
    view of session 0); and the ground truth saved with them (NaN where none). The replay's config applies."""
    try:
        pipeline = LoopClosurePipeline.load(directory, verifier, encoder, config=config, prior_verifier=prior_verifier)
        prior_truth = load_ground_truth(Path(directory))
    except (FileNotFoundError, StateError) as error:
        raise UsageError(f"--prior-map: {error}") from None
    prior_poses = pipeline.positions(full=True).copy()
    pipeline.start_session()
    return pipeline, prior_poses, prior_truth


def session_truth(prior_truth: np.ndarray, ground_truth: Trajectory, stamps: np.ndarray) -> np.ndarray:
    """T_world_base of every keyframe from its own session's ground truth: the map's saved truth for the
    earlier sessions' keyframes, the bag's, by stamp, for the new session's."""
    new = ground_truth.poses_at(stamps[len(prior_truth) :]).reshape(-1, 4, 4)
    return np.concatenate([prior_truth, new])


def inter_session(pipeline: LoopClosurePipeline, loops: list[LoopRecord]) -> list[LoopRecord]:
    return [loop for loop in loops if not pipeline.same_session(loop.source_id, loop.target_id)]


def within_sessions(pipeline: LoopClosurePipeline, loops: list[LoopRecord]) -> list[LoopRecord]:
    """The loops the usual evaluation can judge: the bag's ground truth covers only its own session."""
    return [loop for loop in loops if pipeline.same_session(loop.source_id, loop.target_id)]


def write_trajectories(out: Path, pipeline: LoopClosurePipeline) -> list[Path]:
    """trajectory_session<N>.txt per session, TUM format, in the common (map) frame."""
    stamps, T_map_base = pipeline.path()
    bounds = [*pipeline.session_starts, len(stamps)]
    paths = []
    for session, (start, end) in enumerate(zip(bounds[:-1], bounds[1:])):
        T = T_map_base[start:end]
        rows = (
            np.column_stack([stamps[start:end], T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat()])
            if end > start
            else np.zeros((0, 8))
        )
        paths.append(out / f"trajectory_session{session}.txt")
        np.savetxt(paths[-1], rows, fmt="%.9f", header="stamp x y z qx qy qz qw (T_map_base, TUM)")
    return paths


def plot_sessions(
    path: Path, pipeline: LoopClosurePipeline, before: np.ndarray, loops: list[LoopRecord], title: str
) -> Path:
    """Two top views: each session in its own frame (session 0 as loaded, the new one in its odometry), and
    the merged map; accepted inter-session loops coloured by edge score, rejected ones thin grey."""
    plt = plots._pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    after = pipeline.positions(full=True)
    bounds = [*pipeline.session_starts, len(after)]
    between = inter_session(pipeline, loops)
    accepted = [loop for loop in between if loop.accepted]
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), layout="constrained")
    norm = Normalize(0.0, 1.0)
    for ax, (name, T) in zip(
        axes, (("before: each session in its own frame", before), ("after: merged into session 0's frame", after))
    ):
        xy = T[:, :3, 3]
        for session, (start, end) in enumerate(zip(bounds[:-1], bounds[1:])):
            colour = SESSION_COLOURS[session % len(SESSION_COLOURS)]
            ax.plot(xy[start:end, 0], xy[start:end, 1], color=colour, lw=1.2, label=f"session {session}")
            ax.plot(xy[start : start + 1, 0], xy[start : start + 1, 1], "o", color=colour, ms=5)
        for edges, style in (
            ([loop for loop in between if not loop.accepted], {"colors": "0.75", "linewidths": 0.5}),
            (accepted, {"cmap": plots.CMAP, "norm": norm, "linewidths": 2.0}),
        ):
            if not edges:
                continue
            collection = LineCollection([xy[[loop.source_id, loop.target_id], :2] for loop in edges], **style)
            if edges is accepted:
                collection.set_array(np.array([loop.edge_score for loop in edges]))
            ax.add_collection(collection)
        ax.set_title(
            f"{name} ({len(accepted)} inter-session loops accepted, {len(between) - len(accepted)} rejected)",
            fontsize=10,
        )
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y (m)")
    axes[0].legend(loc="best", fontsize=8)
    fig.colorbar(
        plt.cm.ScalarMappable(norm=norm, cmap=plots.CMAP),
        ax=axes,
        shrink=0.8,
        label="accepted inter-session loop: " + plots.edge_label(loops),
    )
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def prior_map_outputs(
    args,
    pipeline: LoopClosurePipeline,
    before: np.ndarray,
    runs: dict[str, list[LoopRecord]],
    keyframes: KeyframeSet,
    T_world_base: np.ndarray,
    T_ground_truth_odom: np.ndarray | None,
) -> tuple[dict, dict]:
    """Write the merged map (with every session's ground truth), the per-session trajectories and the plot;
    judge the sessions. Returns summary.json's `prior_map` and the evaluation for the table. `runs`: every
    verified pair by method, the primary method's (args.method) first."""
    session = len(pipeline.session_starts) - 1
    T_map_odom = pipeline.session_T_map_odom(session) if session > 0 else None
    merged = Path(args.save_map or args.out / "merged_map")
    pipeline.save(merged, T_world_base)
    trajectories = write_trajectories(args.out, pipeline)
    between = {name: inter_session(pipeline, records) for name, records in runs.items()}
    before = np.concatenate([before, pipeline.keyframes.poses[len(before) :]])  # the new session: odometry
    evaluation = evaluate_sessions(
        keyframes, pipeline.session_starts, T_world_base, between, before, T_map_odom, T_ground_truth_odom
    )
    written = None
    if not args.no_plots and len(before):
        written = str(
            plot_sessions(
                args.out / "sessions.png",
                pipeline,
                before,
                runs[args.method],
                f"{Path(args.bag).name} merged into {Path(args.prior_map).name}",
            )
        )
    checks = evaluation.checks.get(args.method, [None] * len(between[args.method]))
    loops = [
        {**loop.as_dict(), **(check.as_dict() if check else {})} for loop, check in zip(between[args.method], checks)
    ]
    return {
        "directory": str(args.prior_map),
        "sessions": list(pipeline.session_starts),
        "T_map_odom": None if T_map_odom is None else T_map_odom.tolist(),
        "T_ground_truth_odom": None if T_ground_truth_odom is None else T_ground_truth_odom.tolist(),
        "inter_session_loops": {
            "accepted": [loop for loop in loops if loop["accepted"]],
            "rejected": [loop for loop in loops if not loop["accepted"]],
        },
        "evaluation": evaluation.as_dict(),
        "merged_map": str(merged),
        "trajectories": [str(p) for p in trajectories],
        "plot": written,
    }, {**evaluation.as_dict(), "new": session}
