#!/usr/bin/env python3
"""Registration benchmark: PREDATOR prob(om)/rand vs FPFH+RANSAC, ICP and GICP on held-out test pairs.

    PYTHONPATH=. python launchless_scripts/benchmark_registration.py --max-pairs-per-bucket 20 --sweep \
        --out runs/benchmark_registration.json --write-markdown docs/BENCHMARKS.md

Data: launchless_scripts/make_training_data.py --spec config/training_data.yaml --splits test.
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

from predator_ros.evaluation.registration_benchmark import (GENERATE_HINT, METHODS, SWEEP_SAMPLES, Clouds, build_method,
                                                            markdown_table, replace_section, run_methods, run_sweep,
                                                            select_pairs, summarize, summarize_sweep, sweep_table)
from predator_ros.registration import DEFAULT_WEIGHTS


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS, help="PREDATOR checkpoint (default: shipped)")
    parser.add_argument("--data-root", type=Path, default=Path("runs/data/synthetic_kitti"), help="generated data root")
    parser.add_argument("--sequences", nargs="+", default=["07", "08", "09"], help="test sequences (default 07 08 09)")
    parser.add_argument("--max-pairs-per-bucket", type=int, default=None,
                        help="at most N pairs per pool (each overlap bucket, KITTI 10 m, loops); default all")
    parser.add_argument("--pools", nargs="+", default=None, metavar="POOL",
                        help="only these pools, e.g. kitti10m 'loop 10-30' 'overlap 30-60' (default all)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS, help="methods to run")
    parser.add_argument("--sweep", action="store_true", help=f"also sweep PREDATOR sampled points {SWEEP_SAMPLES}")
    parser.add_argument("--num-samples", type=int, default=1000, help="PREDATOR sampled points (default 1000)")
    parser.add_argument("--cached-clouds", action="store_true",
                        help="use the cached voxelised clouds instead of raw scans (faster; timings exclude voxelising)")
    parser.add_argument("--seed", type=int, default=0, help="seeds pair subsampling, sampling and RANSAC")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--out", type=Path, default=None, help="write per-pair records and tables as JSON")
    parser.add_argument("--write-markdown", type=Path, default=None, help="replace the '## Registration' section here")
    parser.add_argument("--note", default="", help="text put at the top of the markdown section (e.g. 'smoke run')")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").is_file() else platform.processor()
    return f"{os.cpu_count()} cores ({cpu}), {platform.machine()}, load average {os.getloadavg()[0]:.1f} at start"


def markdown(args, argv, rows, sweep_rows, started, host) -> str:
    shown = [("'<the note above>'" if i and argv[i - 1] == "--note" else shlex.quote(a)) for i, a in enumerate(argv)]
    command = "PYTHONPATH=. python launchless_scripts/benchmark_registration.py " + " ".join(shown)
    parts = [args.note,
             f"Command:\n\n```\n{command}\n```",
             f"Machine: {host}. Run {started:%Y-%m-%d %H:%M} UTC. Weights: `{args.weights}`. Clouds: "
             f"{'cached voxelised' if args.cached_clouds else 'raw scans'} of sequences {' '.join(args.sequences)}.",
             "RR: registration recall (RTE < 2 m, RRE < 5 deg); RTE/RRE: means over the successes; '+ICP': "
             "point-to-plane ICP from the RANSAC pose (ICP and GICP rows start from identity). IR: inlier ratio of "
             "the correspondences (0.6 m); FMR: share of pairs with IR > 5 %. Times are medians per pair; "
             "'encoded': `register_encoded` with both clouds already encoded.",
             markdown_table(rows)]
    if not any(row["group"] == "loop" for row in rows):
        parts.append("No loop pairs: the pair lists of these sequences hold none (no revisit was mined).")
    if sweep_rows:
        parts += ["Sampled points sweep (paper Table 1 style), RANSAC alone, cached tier:", sweep_table(sweep_rows)]
    return "\n\n".join(p for p in parts if p)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if not args.data_root.is_dir():
        sys.exit(f"error: data root {args.data_root} does not exist; {GENERATE_HINT}")
    uses_predator = args.sweep or any(m.startswith("predator_") for m in args.methods)
    if uses_predator and not args.weights.is_file():
        sys.exit(f"error: PREDATOR weights {args.weights} not found; train with launchless_scripts/train.py "
                 "--config config/train_cpu_lean.yaml and pass --weights runs/cpu_lean/best_model.pt, "
                 "or run only classical --methods")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    started, host = datetime.datetime.now(datetime.timezone.utc), machine()
    try:
        pairs = select_pairs(args.data_root, args.sequences, args.max_pairs_per_bucket, args.seed, args.pools)
    except FileNotFoundError as error:
        sys.exit(f"error: {error}")
    model = None
    if uses_predator:
        from predator_ros.registration.predator import load_model

        model = load_model(args.weights)
    methods = {name: build_method(name, model=model, num_samples=args.num_samples, seed=args.seed)
               for name in args.methods}
    clouds = Clouds(args.data_root, cached=args.cached_clouds)
    progress = not args.no_progress
    print(f"{len(pairs)} pairs from {' '.join(args.sequences)}; methods {' '.join(methods)}", flush=True)
    records = run_methods(pairs, clouds, methods, progress)
    rows = summarize(records)
    sweep_records = run_sweep(pairs, clouds, model, seed=args.seed, progress=progress) if args.sweep else []
    sweep_rows = summarize_sweep(sweep_records) if sweep_records else []
    print(markdown_table(rows))
    if sweep_rows:
        print(sweep_table(sweep_rows))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"command": argv, "machine": host, "started": started.isoformat(),
                                        "rows": rows, "sweep": sweep_rows, "records": records,
                                        "sweep_records": sweep_records}, indent=1, default=str))
        print(f"wrote {args.out}")
    if args.write_markdown:
        path = args.write_markdown
        document = path.read_text() if path.is_file() else "# Benchmarks\n"
        path.write_text(replace_section(document, "## Registration", markdown(args, argv, rows, sweep_rows, started, host)))
        print(f"wrote section '## Registration' of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
