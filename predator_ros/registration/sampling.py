"""Interest-point sampling from per-point scores (PREDATOR Sec. 4, Tab. 1).

The score of a point is overlap x matchability ('om'). 'prob_om' spreads samples over the likely
overlap, 'topk' takes the best scores but clusters them, 'rand' ignores the scores (ablation).
"""

from __future__ import annotations

import numpy as np


def sample_indices(
    num_points: int, k: int, mode: str, rng: np.random.Generator, scores: np.ndarray | None = None
) -> np.ndarray:
    """Indices of up to `k` distinct points chosen from `num_points` by `mode`.

    All points are returned (in order) when k >= num_points. 'prob_om' never draws a point of
    score 0, so it returns fewer than k points when fewer than k have a positive score, and falls
    back to uniform sampling when none has.
    """
    if k >= num_points:
        return np.arange(num_points)
    if mode == "rand":
        return np.sort(rng.choice(num_points, size=k, replace=False))
    if scores is None or len(scores) != num_points:
        raise ValueError(f"sampling '{mode}' needs one score per point")
    scores = np.clip(np.nan_to_num(np.asarray(scores, dtype=np.float64), nan=0.0), 0.0, None)
    if mode == "topk":
        top = np.argpartition(-scores, k - 1)[:k]
        return top[np.argsort(-scores[top], kind="stable")]
    if mode == "prob_om":
        positive = np.count_nonzero(scores)
        if positive == 0:
            return np.sort(rng.choice(num_points, size=k, replace=False))
        chosen = rng.choice(num_points, size=min(k, positive), replace=False, p=scores / scores.sum())
        return np.sort(chosen)
    raise ValueError(f"unknown sampling mode {mode!r}")
