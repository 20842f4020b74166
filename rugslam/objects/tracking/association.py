"""Gated Hungarian assignment: the one matching step every tracker here uses."""

from __future__ import annotations

import numpy as np

from rugslam.eval.mot import min_cost_matching


def gated_assignment(cost: np.ndarray, gate: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one matches among pairs with ``cost <= gate``.

    ``gate`` is a scalar or broadcasts against ``cost`` (e.g. one adaptive threshold per row).
    Returns matched (row, column) index arrays.
    """
    cost = np.asarray(cost, float)
    return min_cost_matching(np.where(cost <= gate, cost, np.nan))


def pixel_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) Euclidean distances between point sets (N, k) and (M, k)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)


def adaptive_gate(speed: np.ndarray, a: float, b: float) -> np.ndarray:
    """The paper's threshold theta = a * sqrt(vx^2 + vy^2) + b, one per track (column vector)."""
    return (a * np.asarray(speed, float) + b)[:, None]
