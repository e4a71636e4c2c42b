"""`make demo`: replay the bundled sample bag (bags/sample_drive) three times and print what loop closure found;
then merge a second session into the first run's map.

1. with the replay's default simulated odometry (2 % scale error, 0.02 deg/m heading drift): the prior
   is good, and ICP from it closes the loops too;
2. with bad odometry (3 % scale error, 0.1 deg/m heading drift, metres of error at the revisits), at the
   defaults: the node re-measures each odometry edge by ICP against the last keyframes
   (pose_graph.odometry_edges), which removes most of that drift before any loop, so the prior is good again;
3. the same bad odometry taken as it is (pose_graph.odometry_edges: odometry, as when the edges cannot be
   measured, e.g. degenerate geometry): the case PREDATOR is here for. ICP from the prior cannot close
   these loops; PREDATOR closes them with no prior and the pose graph removes the drift.
Both verify with PREDATOR (shipped weights) and compare ICP from the prior and FPFH + RANSAC on the
same candidates. Then a second session: the first run's map (saved with --save-map) is loaded with
--prior-map and bags/sample_drive_reverse (the same area the other way round, from another start, in its
own odometry frame) is merged into it; its table has rows for the loops within the new session and for those
between the sessions, each session judged against its own ground truth (the map keeps the first run's), the
ATE per session and of the merged map, and the error of the estimated T_map_odom against the truth.
Should the weights file be missing (e.g. a checkout without it), the demo says so and verifies with
FPFH + RANSAC, so the whole flow still runs. Outputs go to runs/demo/<run>/ (of the working directory).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from predator_ros.registration import DEFAULT_WEIGHTS
from predator_ros.replay import command
from predator_ros.share import SAMPLE_BAG, SAMPLE_CONFIG, SAMPLE_REVERSE_BAG

OUT = Path("runs") / "demo"
BAD = "bad odometry: 3 % scale error and 0.1 deg/m heading drift"
RUNS = (  # name, --drift, what it is, extra options
    ("good_odometry", "0.02,0.02", "simulated odometry with 2 % scale error and 0.02 deg/m heading drift", []),
    ("bad_odometry", "0.03,0.1", f"{BAD}, edges re-measured by ICP (the default)", []),
    (
        "bad_odometry_as_given",
        "0.03,0.1",
        f"{BAD}, taken as it is (odometry_edges: odometry)",
        ["--set", "pose_graph.odometry_edges=odometry"],
    ),
)
MAP = OUT / "good_odometry" / "map"  # the first run's map: session 0 of the multi-session run


def main() -> int:
    for bag in (SAMPLE_BAG, SAMPLE_REVERSE_BAG):
        if not bag.is_dir():
            print(
                f"demo: the sample bag is not at {bag}; install the package (make setup) to put it there",
                file=sys.stderr,
            )
            return 2
    method = "predator"
    if not DEFAULT_WEIGHTS.is_file():
        method = "fpfh_ransac"
        print(
            f"demo: the PREDATOR weights {DEFAULT_WEIGHTS} are missing, so this run verifies "
            "loops with FPFH + RANSAC to show the full flow; with the weights in place it uses PREDATOR.",
            flush=True,
        )
    for number, (name, drift, description, options) in enumerate(RUNS, 1):
        out = OUT / name
        print(
            f"\ndemo {number}/{len(RUNS)}: replaying {SAMPLE_BAG.name} (150 scans, 376 m, three "
            f"revisits) with {description}; --method {method} --compare",
            flush=True,
        )
        save = ["--save-map", str(MAP)] if out == MAP.parent else []
        code = command.main(
            [
                str(SAMPLE_BAG),
                "--method",
                method,
                "--compare",
                "--config",
                str(SAMPLE_CONFIG),
                "--drift",
                drift,
                "--out",
                str(out),
                *save,
                *options,
            ]
        )
        if code != 0:
            return code
        print(
            f"demo: plots {out / 'trajectory.png'} and {out / 'overlap_pair.png'}; summary {out / 'summary.json'}; "
            f"output bag {out / 'replay'}"
        )
    return second_session(method)


def second_session(method: str) -> int:
    """Merge bags/sample_drive_reverse into the good-odometry run's map, with no prior between them."""
    out = OUT / "second_session"
    print(
        f"\ndemo: a second session, {SAMPLE_REVERSE_BAG.name} (the same area the other way round, another start, "
        f"its own odometry frame), merged into {MAP} with --prior-map; --method {method}",
        flush=True,
    )
    code = command.main(
        [
            str(SAMPLE_REVERSE_BAG),
            "--method",
            method,
            "--config",
            str(SAMPLE_CONFIG),
            "--prior-map",
            str(MAP),
            "--out",
            str(out),
        ]
    )
    if code != 0:
        return code
    print(
        f"demo: second session: {merge_line(json.loads((out / 'summary.json').read_text())['prior_map'])}; "
        f"plot {out / 'sessions.png'}"
    )
    return 0


def merge_line(prior: dict) -> str:
    """One line of summary.json's prior_map, as the table above gives it: the inter-session loops, judged
    against both sessions' ground truth, and T_map_odom against the truth."""
    loops, evaluation = prior["inter_session_loops"], prior["evaluation"]
    text = f"inter-session loops {len(loops['accepted'])} accepted, {len(loops['rejected'])} rejected"
    metrics = next(iter(evaluation["inter_session"]["methods"].values()), {})
    if "correct" in metrics:
        text += (
            f" ({metrics['correct']} correct, revisit events {metrics['revisit_events_found']}/"
            f"{metrics['revisit_events']} closed)"
        )
    if prior["T_map_odom"] is None:
        return text + "; T_map_odom not found (no inter-session loop accepted)"
    error = evaluation["T_map_odom_error"]
    if error is None:
        return text + "; T_map_odom not judged (no ground truth)"
    return text + f"; T_map_odom {error['translation_m']:.2f} m / {error['rotation_deg']:.2f} deg from the truth"


if __name__ == "__main__":
    sys.exit(main())
