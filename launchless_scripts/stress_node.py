#!/usr/bin/env python3
"""Flood a `registrar` process and report what became of every cloud (predator_ros.benchmarks.node_stress).

Example (the command behind docs/BENCHMARKS.md, section Reliability):
    python launchless_scripts/stress_node.py --rate 50 --duration 30 --write docs/BENCHMARKS.md
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install

from predator_ros.benchmarks.node_stress import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
