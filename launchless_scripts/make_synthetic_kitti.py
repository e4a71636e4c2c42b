#!/usr/bin/env python3
"""Thin entry point of `predator-ros make-synthetic-kitti` (--help for its options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("make-synthetic-kitti")
