"""One replay run: open the bag, choose odometry and verification, replay, write the report.

Shared by --fast (run_fast, here) and --realtime (realtime.run_realtime): both resolve
inputs with `prepare` and finish with `finish`, so their summaries have the same schema.
"""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from predator_ros.bags.reader import BagInput, ReplayError, UsageError
from predator_ros.bags.writer import OutputBag
from predator_ros.evaluation import ComparedMethod, Comparison, DriftingOdometry, KeyframeSet, write_json
from predator_ros.evaluation.report import write_report
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates

OUTPUT_BAG = "replay"  # <out>/replay/replay.mcap


@dataclass
class RunResult:
    table: str
    scans: int
    fault: str | None
    interrupted: bool
    summary: dict


@dataclass
class Prepared:
    bag: BagInput
    config: MappingConfig  # with odometry.source and the method's acceptance adjustments
    odometry: dict  # how odometry is obtained, for the summary
    drift: DriftingOdometry | None


def prepare(args, config: MappingConfig) -> Prepared:
    """Open the bag and decide where odometry comes from (see replay.py's docstring)."""
    bag = BagInput(
        args.bag,
        args.topic,
        args.odometry_topic,
        args.ground_truth_topic,
        args.fields,
        use_odometry=not args.kiss_icp,
        time_field=config.scan.time_field,
    )
    topics, drift = bag.topics, None
    if args.kiss_icp or (topics.odometry is None and topics.ground_truth is None):
        odometry, source = {"source": "kiss_icp"}, "kiss_icp"
    elif topics.odometry is not None:
        odometry, source = {"source": "topic", "topic": topics.odometry}, "topic"
    else:
        odometry, source = (
            {
                "source": "ground_truth_with_drift",
                "topic": topics.ground_truth,
                "scale": args.drift.scale,
                "yaw_deg_per_m": args.drift.yaw_deg_per_m,
            },
            "topic",
        )
        drift = DriftingOdometry(args.drift)
    config = with_updates(config, {"odometry.source": source})
    return Prepared(bag, config, odometry, drift)


def verification_for(method: str, args):
    """build_verification with a missing PREDATOR checkpoint as a UsageError that says what to do."""
    from predator_ros.mapping.verifiers import build_verification
    from predator_ros.registration import DEFAULT_WEIGHTS, WeightsNotFoundError

    try:
        return build_verification(method, args.weights, args.device)
    except WeightsNotFoundError:
        raise UsageError(
            f"PREDATOR weights not found at {args.weights or DEFAULT_WEIGHTS}: pass --weights "
            f"<checkpoint.pt> or verify with another method, e.g. --method fpfh_ransac"
        ) from None
    except ValueError as error:  # e.g. damaged weights (model.CheckpointError)
        raise UsageError(f"--method {method}: {error}") from None


def comparison_for(args, config: MappingConfig) -> Comparison | None:
    if not args.compare:
        return None
    methods = [
        ComparedMethod(name, verification_for(name, args).registration.register, config.acceptance)
        for name in args.compare
    ]
    return Comparison(methods, config.keyframe.voxel_size)


def header(args, prepared: Prepared, mode: str) -> dict:
    topics = prepared.bag.topics
    return {
        "bag": str(args.bag),
        "mode": mode,
        "method": args.method,
        "input": {
            "points_topic": topics.points,
            "fields": list(topics.fields),
            "odometry": prepared.odometry,
            "ground_truth_topic": topics.ground_truth,
            "unused_time_field": prepared.bag.unused_time_field or None,
            "messages": topics.counts,
            "types": topics.types,
        },
        "config": prepared.config,
        "outputs": {"bag": str(args.out / OUTPUT_BAG)},
    }


def output_bag(args) -> OutputBag:
    target = args.out / OUTPUT_BAG
    if target.exists():
        shutil.rmtree(target)  # a previous run's output
    return OutputBag(target, args.node_name)


def progress_bar(args, total: int, method: str) -> tqdm:
    return tqdm(
        total=total,
        unit="scan",
        desc=f"replay ({method})",
        dynamic_ncols=True,
        disable=True if args.no_progress else None,
        file=sys.stderr,
    )


def finish(
    args,
    head: dict,
    started: float,
    scans: int,
    skipped: dict,
    fault: str | None,
    interrupted: bool,
    stats: dict,
    extra_timings: dict,
    report_inputs: dict,
) -> RunResult:
    """Write summary.json and plots for a finished (or faulted) run."""
    wall = time.perf_counter() - started
    if fault is None and scans and sum(skipped.values()) == scans:
        fault = f"no usable point clouds: all {scans} were skipped ({', '.join(skipped)})"
    head = {
        **head,
        "config": head["config"].to_dict(),
        "status": {"ok": fault is None, "complete": fault is None, "error": fault},
        "wall_time_s": wall,
        "scans_per_s": scans / wall if wall > 0 else None,
    }
    counts = {
        "scans_read": scans,
        "clouds_skipped": skipped,
        **stats["counts"],
        **{k: stats[k] for k in ("rejected", "dropped", "evictions", "odometry_breaks")},
    }
    timings = {"pipeline": stats["timings"], **extra_timings}
    summary, table = write_report(
        args.out, head, counts=counts, timings=timings, make_plots=not args.no_plots, **report_inputs
    )
    return RunResult(table, scans, fault, interrupted, summary)


def write_failure(args, error: str) -> None:
    """summary.json of a run that could not start (unusable bag or option)."""
    write_json(
        args.out / "summary.json",
        {
            "bag": str(args.bag),
            "mode": "realtime" if args.realtime else "fast",
            "method": args.method,
            "status": {"ok": False, "complete": False, "error": error},
        },
    )


def run_fast(args, config: MappingConfig) -> RunResult:
    from predator_ros.replay.in_process import FastReplay

    started = time.perf_counter()
    prepared = prepare(args, config)
    outputs = None
    try:
        verification = verification_for(args.method, args)
        comparison = comparison_for(args, prepared.config)
        verifier = comparison.wrap(verification.verifier) if comparison else verification.verifier
        prior_poses = None
        if args.prior_map:
            from predator_ros.replay.multi_session import load_prior_map

            pipeline, prior_poses, prior_truth = load_prior_map(
                args.prior_map, prepared.config, verifier, verification.encoder, verification.prior_verifier
            )
        else:
            pipeline = LoopClosurePipeline(prepared.config, verifier, verification.encoder, verification.prior_verifier)
        if comparison:
            comparison.odometry_between = pipeline.odometry_between
        outputs = output_bag(args)
        replay = FastReplay(
            prepared.bag, pipeline, args.method, outputs, prepared.drift, own_frame=prior_poses is not None
        )
        fault, interrupted = None, False
        with progress_bar(args, prepared.bag.scan_count, args.method) as progress:
            try:
                replay.run(progress)
            except ReplayError as error:
                fault = str(error)
            except KeyboardInterrupt:
                fault, interrupted = "interrupted: the outputs hold what was replayed until then", True
        replay.finish()
    finally:
        if outputs is not None:
            outputs.close()
        prepared.bag.close()
    extra = {
        "registration_total_s": dict(replay.stage_totals),
        "comparison_total_s": {m.name: sum(r.time_s for r in m.records) for m in comparison.methods}
        if comparison
        else {},
    }
    head = header(args, prepared, "fast")
    keyframes = KeyframeSet.from_pipeline(pipeline)
    runs = {args.method: replay.loops, **({m.name: m.records for m in comparison.methods} if comparison else {})}
    T_world_base = (
        replay.ground_truth.poses_at(keyframes.stamps).reshape(-1, 4, 4) if len(replay.ground_truth) else None
    )
    sessions = None
    if prior_poses is not None:
        from predator_ros.replay.multi_session import prior_map_outputs, session_truth, within_sessions

        T_world_base = session_truth(prior_truth, replay.ground_truth, keyframes.stamps)
        head["prior_map"], sessions = prior_map_outputs(
            args, pipeline, prior_poses, runs, keyframes, T_world_base, replay.T_ground_truth_odom
        )
        runs = {name: within_sessions(pipeline, records) for name, records in runs.items()}  # those between: above
        T_world_base = T_world_base.copy()
        T_world_base[: pipeline.session_starts[-1]] = np.nan  # the loops within the new session: its own truth
    elif args.save_map:
        head["outputs"]["map"] = str(pipeline.save(args.save_map, T_world_base))
    inputs = {
        "keyframes": keyframes,
        "loops": runs.pop(args.method),
        "comparison": runs,
        "T_world_base": T_world_base,
        "pairs": replay.kept_pairs(),
        "sessions": sessions,
    }
    return finish(
        args,
        head,
        started,
        replay.scans_read,
        dict(replay.skipped),
        fault,
        interrupted,
        pipeline.stats.as_dict(),
        extra,
        inputs,
    )
