#!/usr/bin/env python3
"""Thin entry point of the relocalization benchmark (--help for its options):
PYTHONPATH=. nice -n 10 python launchless_scripts/benchmark_relocalization.py --write-markdown docs/BENCHMARKS.md"""

import sys

from predator_ros.benchmarks.relocalization import main

if __name__ == "__main__":
    sys.exit(main())
