#!/usr/bin/env python3
"""Replay a bag through the loop-closure pipeline (same as the `replay_bag` console script).

Examples:
  python launchless_scripts/replay_bag.py bags/sample_drive --method fpfh_ransac --compare --out runs/sample
  python launchless_scripts/replay_bag.py my.bag --realtime --rate 0.5   # into a running registrar
Run with --help for every option.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install

from predator_ros.replay.command import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
