"""Gated Hungarian assignment: the one matching step every tracker (and the metrics) use."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def min_cost_matching(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian matching over the finite entries of ``cost`` (NaN/inf = forbidden pair).

    Forbidden pairs get a cost larger than any sum of allowed ones, so the solver first
    maximises the number of allowed matches, then minimises their total; forbidden pairs it
    still returns are dropped.
    """
    if cost.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    valid = np.isfinite(cost)
    if not valid.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    big = 1.0 + 2.0 * (np.abs(cost[valid]).sum() + 1.0)
    rows, cols = linear_sum_assignment(np.where(valid, cost, big))
    keep = valid[rows, cols]
    return rows[keep].astype(np.int64), cols[keep].astype(np.int64)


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


def gated_matching(
    cost: np.ndarray, gate: np.ndarray | float, max_weight: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Gated one-to-one matches, row by row either the paper's rule or by weight.

    Rows with ``max_weight`` False (all of them when None: :func:`gated_assignment`) are matched
    as many as possible first, then at least total cost (a Hungarian over costs, the paper's).
    Rows with ``max_weight`` True count for ``gate - cost``, how far inside its gate a pair
    lies, so in a crowd one good match is not traded for two poor ones (SORT's and ByteTrack's
    Hungarian on affinities). Returns matched (row, column) index arrays.
    """
    cost = np.asarray(cost, float)
    weight = np.zeros(cost.shape[0], bool) if max_weight is None else np.asarray(max_weight, bool)
    if not weight.any():
        return gated_assignment(cost, gate)
    if cost.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    margin = np.broadcast_to(np.asarray(gate, float), cost.shape) - cost
    allowed = np.isfinite(margin) & (margin >= 0)
    if not allowed.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # rows of the paper's rule: a bonus above any total of the others, so each match counts first
    bonus = 1.0 + 2.0 * (np.abs(cost[allowed]).sum() + np.abs(margin[allowed]).sum() + 1.0)
    value = np.where(weight[:, None], margin, bonus - cost)
    rows, cols = linear_sum_assignment(np.where(allowed, -value, 0.0))
    keep = allowed[rows, cols]
    return rows[keep].astype(np.int64), cols[keep].astype(np.int64)
