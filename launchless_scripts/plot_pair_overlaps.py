#!/usr/bin/env python3
"""Thin entry point of `predator-ros plot pair-overlaps` (--help for its options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("plot", "pair-overlaps")
