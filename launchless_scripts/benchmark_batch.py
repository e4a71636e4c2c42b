#!/usr/bin/env python3
"""`predator-ros benchmark batch`, from a checkout (`predator-ros benchmark batch --help` for the options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("benchmark", "batch")
