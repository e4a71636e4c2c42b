"""`make demo`: replay the bundled sample bag (bags/sample_drive) twice and print what loop closure found.

1. with the replay's default simulated odometry (2 % scale error, 0.02 deg/m heading drift): the prior
   is good, and ICP from it closes the loops too;
2. with bad odometry (3 % scale error, 0.1 deg/m heading drift, metres of error at the revisits): the
   case PREDATOR is here for. ICP from the prior cannot close these loops; PREDATOR closes them and the
   pose graph removes most of the drift.
Both verify with PREDATOR (shipped weights) and compare ICP from the prior and FPFH + RANSAC on the
same candidates. Should the weights file be missing (e.g. a checkout without it), the demo says so and
verifies with FPFH + RANSAC, so the whole flow still runs. Outputs go to runs/demo/<run>/ (of the working directory).
"""

from __future__ import annotations

import sys
from pathlib import Path

from predator_ros.registration import DEFAULT_WEIGHTS
from predator_ros.replay import command
from predator_ros.share import SAMPLE_BAG, SAMPLE_CONFIG

OUT = Path("runs") / "demo"
RUNS = (("good_odometry", "0.02,0.02", "simulated odometry with 2 % scale error and 0.02 deg/m heading drift"),
        ("bad_odometry", "0.03,0.1", "bad odometry: 3 % scale error and 0.1 deg/m heading drift"))


def main() -> int:
    if not SAMPLE_BAG.is_dir():
        print(f"demo: the sample bag is not at {SAMPLE_BAG}; install the package (make setup) to put it there",
              file=sys.stderr)
        return 2
    method = "predator"
    if not DEFAULT_WEIGHTS.is_file():
        method = "fpfh_ransac"
        print(f"demo: the PREDATOR weights {DEFAULT_WEIGHTS} are missing, so this run verifies "
              "loops with FPFH + RANSAC to show the full flow; with the weights in place it uses PREDATOR.", flush=True)
    for number, (name, drift, description) in enumerate(RUNS, 1):
        out = OUT / name
        print(f"\ndemo {number}/{len(RUNS)}: replaying {SAMPLE_BAG.name} (150 scans, 376 m, three "
              f"revisits) with {description}; --method {method} --compare", flush=True)
        code = command.main([str(SAMPLE_BAG), "--method", method, "--compare", "--config", str(SAMPLE_CONFIG),
                            "--drift", drift, "--out", str(out)])
        if code != 0:
            return code
        print(f"demo: plots {out / 'trajectory.png'} and {out / 'overlap_pair.png'}; summary {out / 'summary.json'}; "
              f"output bag {out / 'replay'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
