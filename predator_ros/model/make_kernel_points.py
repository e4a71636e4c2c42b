"""Create the rigid KPConv kernel shipped with the model: a centre point plus 14 points on the
unit sphere, spread by minimising their Coulomb repulsion energy (sum of 1 / distance).

Deterministic (fixed seed, fixed iteration count); run once, the result is committed as
predator_ros/model/kernel_points_k15.npy. The model scales the shell to its kernel radius.

    predator-ros make-kernel-points [--output PATH]
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.tool import tool

SHELL_POINTS = 14
SEED = 0
ITERATIONS = 5000
STEP = 0.01
DEFAULT_OUTPUT = Path(__file__).with_name("kernel_points_k15.npy")


def repulsion_gradient(points: np.ndarray) -> np.ndarray:
    """Gradient of sum_{i<j} 1/|p_i - p_j| with respect to each point."""
    diff = points[:, None, :] - points[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    np.fill_diagonal(dist, np.inf)
    return -(diff / dist[..., None] ** 3).sum(axis=1)


def optimise_shell(count: int, seed: int, iterations: int, step: float) -> np.ndarray:
    """Points on the unit sphere after projected gradient descent on the repulsion energy."""
    points = np.random.default_rng(seed).normal(size=(count, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    for _ in range(iterations):
        points -= step * repulsion_gradient(points)
        points /= np.linalg.norm(points, axis=1, keepdims=True)
    return points


def command(output: Annotated[Path, typer.Option()] = DEFAULT_OUTPUT) -> int:
    shell = optimise_shell(SHELL_POINTS, SEED, ITERATIONS, STEP)
    kernel = np.concatenate([np.zeros((1, 3)), shell])
    np.save(output, kernel)
    chord = np.linalg.norm(shell[:, None] - shell[None], axis=-1)
    np.fill_diagonal(chord, np.inf)
    print(f"wrote {output}: {len(kernel)} points, min shell chord {chord.min():.4f}")


main = tool(command)
