#!/usr/bin/env python3
"""Thin entry point of `predator-ros calibrate-acceptance` (--help for its options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("calibrate-acceptance")
