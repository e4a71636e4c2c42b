"""Registration benchmark: PREDATOR vs FPFH+RANSAC, ICP and GICP on held-out test pairs,
and a back-end sweep (correspondence filter, sampled points, sampling mode, robust estimator, checkpoints).

    predator-ros benchmark registration --max-pairs-per-bucket 20 \
        --out runs/benchmark_registration.json --write-markdown docs/BENCHMARKS.md
    predator-ros benchmark registration --max-pairs-per-bucket 25 --methods \
        --sweep --sweep-weights predator_ros/weights/predator_cpu_lean.pt train_state/cpu_lean/last.pt \
        --out runs/backend_sweep.json --write-markdown docs/BENCHMARKS.md

The first writes the '## Registration' section, the second its '### Back-end sweep' subsection.
Data: predator-ros make-data --spec config/training_data.yaml --splits test.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import sys
from pathlib import Path

from predator_ros.benchmarks.registration import (
    GENERATE_HINT,
    SWEEP_SAMPLES,
    Clouds,
    back_end_grid,
    build_method,
    load_weights,
    markdown_table,
    run_methods,
    run_sweep,
    select_pairs,
    summarize,
    summarize_sweep,
    sweep_table,
)
from predator_ros.benchmarks.results import store, write_section
from predator_ros.registration import DEFAULT_WEIGHTS, METHODS, SAMPLING_MODES, RegistrationConfig
from predator_ros.registration.config import ESTIMATORS

SECTION, SWEEP_SECTION = "## Registration", "### Back-end sweep"


DEFAULT_GRID = f"mutual,union/{','.join(map(str, SWEEP_SAMPLES))}/{','.join(SAMPLING_MODES[:2])}/{','.join(ESTIMATORS)}"


def grid_spec(text: str) -> list:
    """'NN/SAMPLES/SAMPLING/ESTIMATORS' (comma lists) -> the BackEnd grid it names."""
    try:
        nn, samples, sampling, estimators = (field.split(",") for field in text.split("/"))
        if (
            not set(nn) <= {"mutual", "union"}
            or not set(sampling) <= set(SAMPLING_MODES)
            or not set(estimators) <= set(ESTIMATORS)
        ):
            raise ValueError(text)
        return back_end_grid([n == "mutual" for n in nn], [int(n) for n in samples], sampling, estimators)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"bad grid {text!r}: want e.g. {DEFAULT_GRID}") from error


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS, help="PREDATOR checkpoint (default: shipped)")
    parser.add_argument("--data-root", type=Path, default=Path("runs/data/synthetic_kitti"), help="generated data root")
    parser.add_argument("--sequences", nargs="+", default=["07", "08", "09"], help="test sequences (default 07 08 09)")
    parser.add_argument(
        "--max-pairs-per-bucket",
        type=int,
        default=None,
        help="at most N pairs per pool (each overlap bucket, KITTI 10 m, loops); default all",
    )
    parser.add_argument(
        "--pools",
        nargs="+",
        default=None,
        metavar="POOL",
        help="only these pools, e.g. kitti10m 'loop 10-30' 'overlap 30-60=15' (=N: at most N of it; default all)",
    )
    parser.add_argument(
        "--methods", nargs="*", default=list(METHODS), choices=METHODS, help="methods to run (none: only the sweep)"
    )
    parser.add_argument("--num-samples", type=int, default=None, help="PREDATOR sampled points (default: the config's)")
    parser.add_argument("--sweep", action="store_true", help="also sweep the back end on cached network outputs")
    parser.add_argument(
        "--sweep-weights",
        type=Path,
        nargs="+",
        default=None,
        help="checkpoints to sweep, model-only or training state (default: --weights)",
    )
    parser.add_argument(
        "--sweep-grid",
        action="append",
        type=grid_spec,
        default=None,
        metavar="NN/SAMPLES/SAMPLING/EST",
        help="a grid of back ends, comma lists per field, e.g. 'mutual/1000,5000/prob_om/robin_gnc'; "
        f"repeat for several (default: the full grid {DEFAULT_GRID})",
    )
    parser.add_argument(
        "--cached-clouds",
        action="store_true",
        help="use the cached voxelised clouds instead of raw scans (faster; timings exclude voxelising)",
    )
    parser.add_argument(
        "--deskew",
        action="store_true",
        help="deskew the scans of swept synthetic sequences (motion distortion) with the ground-truth motion of the "
        "step before, as the node deskews clouds with point times; the pairs stay those mined on the raw scans",
    )
    parser.add_argument("--seed", type=int, default=0, help="seeds pair subsampling, sampling and RANSAC")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--out", type=Path, default=None, help="write per-pair records and tables as JSON")
    parser.add_argument(
        "--write-markdown",
        type=Path,
        default=None,
        help=f"replace the '{SECTION}' section (methods) and its '{SWEEP_SECTION}' (sweep) here",
    )
    parser.add_argument("--note", default="", help="text put at the top of the markdown section (e.g. 'smoke run')")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def machine() -> str:
    cpu = (
        next(
            (
                line.split(":", 1)[1].strip()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")
            ),
            platform.processor(),
        )
        if Path("/proc/cpuinfo").is_file()
        else platform.processor()
    )
    return f"{os.cpu_count()} cores ({cpu}), {platform.machine()}, load average {os.getloadavg()[0]:.1f} at start"


def command_line(argv) -> str:
    shown = [("'<the note above>'" if i and argv[i - 1] == "--note" else shlex.quote(a)) for i, a in enumerate(argv)]
    return "predator-ros benchmark registration " + " ".join(shown)


def run_line(args, started, host, weights: str) -> str:
    return (
        f"Machine: {host}. Run {started:%Y-%m-%d %H:%M} UTC. Weights: {weights}. Clouds: "
        f"{'cached voxelised' if args.cached_clouds else 'raw scans'}{', deskewed' if args.deskew else ''} of "
        f"sequences {' '.join(args.sequences)}."
    )


def markdown(args, argv, rows, started, host) -> str:
    defaults = RegistrationConfig()
    parts = [
        args.note,
        f"Command:\n\n```\n{command_line(argv)}\n```",
        run_line(args, started, host, f"`{args.weights}`"),
        f"PREDATOR back end: the RegistrationConfig defaults ({'mutual' if defaults.mutual else 'union'} "
        f"nearest neighbours, {args.num_samples or defaults.num_samples} sampled points, {defaults.estimator}).",
        "RR: registration recall (RTE < 2 m, RRE < 5 deg); RTE/RRE: means over the successes; '+ICP': "
        "point-to-plane ICP from the robust estimate (ICP and GICP rows start from identity). IR: inlier "
        "ratio of the correspondences (0.6 m); FMR: share of pairs with IR > 5 %. Times are medians per "
        "pair; 'encoded': `register_encoded` with both clouds already encoded. 'overlap <20': the pairs "
        "of 'overlap 10-30' below 20 %.",
        markdown_table(rows),
    ]
    if not any(row["group"] == "loop" for row in rows):
        parts.append("No loop pairs: the pair lists of these sequences hold none (no revisit was mined).")
    return "\n\n".join(p for p in parts if p)


def sweep_markdown(args, argv, sweep_rows, started, host, weights) -> str:
    parts = [
        args.note,
        f"Command:\n\n```\n{command_line(argv)}\n```",
        run_line(args, started, host, ", ".join(f"`{w}`" for w in weights)),
        "Same network output per pair and checkpoint (each cloud encoded once), only the back end varies; "
        "no ICP. RR per group (pairs in brackets; 'loop'/'overlap' pools as in the table above, '<20' is "
        "the part of 10-30 below 20 % overlap). Times: medians over all pairs of the back end alone "
        "(sample, match descriptors, robust estimate), cached (+ network match = `register_encoded`) "
        "and one-shot (+ encoding both clouds = `register`), without ICP.",
        sweep_table(sweep_rows),
    ]
    return "\n\n".join(p for p in parts if p)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if not args.data_root.is_dir():
        sys.exit(f"error: data root {args.data_root} does not exist; {GENERATE_HINT}")
    uses_predator = "predator" in args.methods
    sweep_weights = (args.sweep_weights or [args.weights]) if args.sweep else []
    for weights in ([args.weights] if uses_predator else []) + sweep_weights:
        if not weights.is_file():
            sys.exit(
                f"error: PREDATOR weights {weights} not found; train with predator-ros train "
                "--config config/train_cpu_lean.yaml and pass --weights runs/cpu_lean/best_model.pt, "
                "or run only classical --methods"
            )
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    started, host = datetime.datetime.now(datetime.UTC), machine()
    try:
        pairs = select_pairs(args.data_root, args.sequences, args.max_pairs_per_bucket, args.seed, args.pools)
    except FileNotFoundError as error:
        sys.exit(f"error: {error}")
    model = None
    if uses_predator:
        from predator_ros.registration.predator import load_model

        model = load_model(args.weights)
    methods = {
        name: build_method(name, model=model, num_samples=args.num_samples, seed=args.seed) for name in args.methods
    }
    try:
        clouds = Clouds(args.data_root, cached=args.cached_clouds, deskew=args.deskew)
    except ValueError as error:
        sys.exit(f"error: {error}")
    progress = not args.no_progress
    print(f"{len(pairs)} pairs from {' '.join(args.sequences)}; methods {' '.join(methods)}", flush=True)
    records = run_methods(pairs, clouds, methods, progress)
    rows = summarize(records)
    if rows:
        print(markdown_table(rows))
    sweep_records = []
    if args.sweep:
        grid = list(dict.fromkeys(b for spec in (args.sweep_grid or [grid_spec(DEFAULT_GRID)]) for b in spec))
        models = {str(weights): load_weights(weights) for weights in sweep_weights}
        sweep_records = run_sweep(pairs, clouds, models, grid, seed=args.seed, progress=progress)
    sweep_rows = summarize_sweep(sweep_records) if sweep_records else []
    if sweep_rows:
        print(sweep_table(sweep_rows))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {
                    "command": argv,
                    "machine": host,
                    "started": started.isoformat(),
                    "rows": rows,
                    "sweep": sweep_rows,
                    "records": records,
                    "sweep_records": sweep_records,
                },
                indent=1,
                default=str,
            )
        )
        print(f"wrote {args.out}")
    if args.write_markdown:
        path = args.write_markdown
        if rows:
            write_section(path, SECTION, markdown(args, argv, rows, started, host))
            store(
                "registration", {"command": argv, "machine": host, "started": started.isoformat(), "rows": rows}, path
            )
        if sweep_rows:
            write_section(
                path, SWEEP_SECTION, sweep_markdown(args, argv, sweep_rows, started, host, sweep_weights), SECTION
            )
        print(f"wrote {path}")
    return 0
