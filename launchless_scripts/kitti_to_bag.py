#!/usr/bin/env python3
"""Thin entry point of `predator-ros kitti-to-bag` (--help for its options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("kitti-to-bag")
