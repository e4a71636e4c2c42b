#!/usr/bin/env python3
"""Thin entry point of `predator-ros benchmark stress` (--help for its options)."""

from predator_ros.cli import run

if __name__ == "__main__":
    run("benchmark", "stress")
