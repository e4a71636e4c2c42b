"""`make demo`: replay the bundled sample bag (bags/sample_drive) and print what loop closure found.

Verification uses PREDATOR with the shipped weights and compares ICP and FPFH + RANSAC on the same
candidates. Should the weights file be missing (e.g. a checkout without it), the demo says so and
verifies with FPFH + RANSAC, so the whole flow still runs. Outputs go to runs/demo/.
"""

from __future__ import annotations

import sys
from pathlib import Path

from predator_ros.registration import DEFAULT_WEIGHTS
from predator_ros.ros import replay

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_BAG = ROOT / "bags" / "sample_drive"
CONFIG = ROOT / "config" / "replay_sample.yaml"
OUT = ROOT / "runs" / "demo"


def main() -> int:
    if not SAMPLE_BAG.is_dir():
        print(f"demo: the sample bag is not at {SAMPLE_BAG}; run the demo from a checkout of the repository",
              file=sys.stderr)
        return 2
    method = "predator"
    if not DEFAULT_WEIGHTS.is_file():
        method = "fpfh_ransac"
        print(f"demo: the PREDATOR weights {DEFAULT_WEIGHTS.relative_to(ROOT)} are missing, so this run verifies "
              "loops with FPFH + RANSAC to show the full flow; with the weights in place it uses PREDATOR.", flush=True)
    print(f"demo: replaying {SAMPLE_BAG.relative_to(ROOT)} (150 scans, 3 revisits at 20-70 % overlap) with "
          f"--method {method} --compare", flush=True)
    code = replay.main([str(SAMPLE_BAG), "--method", method, "--compare", "--config", str(CONFIG), "--out", str(OUT)])
    if code == 0:
        print(f"demo: plots {OUT / 'trajectory.png'} and {OUT / 'overlap_pair.png'}; summary {OUT / 'summary.json'}; "
              f"output bag {OUT / 'replay'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
