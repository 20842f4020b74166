"""Best-of-K futures that cover the possibilities: the chosen future, then memories spread out.

MANTRA's K candidates are the futures decoded from the K memories most similar to a history.
Similar memories tend to hold similar manoeuvres, so the K futures are often near-duplicates
and best-of-K gains little over one of them. The paper motivates multimodal output; this is
one way to get it without retraining, a greedy farthest-point order over the futures' end
points (where they differ most):

1. the first candidate is the one future the selection made (rugslam's K=1 prediction), so
   best-of-K is never worse than K=1;
2. candidate j+1 (j = 1, 2, ...) is, among the ``ceil(pool_ratio * (j + 1)) - 1`` memories
   most similar to the history, the one whose end point is farthest from those of the
   candidates taken so far.

The pool grows with j, so the order is nested: its first K are the spread set for K, for every
K at once (best-of-5 and best-of-20 come from one call, and a caller asking fewer gets a
prefix). A ratio near 1 keeps the most similar memories (plausible, alike); a large one reaches
dissimilar memories (diverse, less plausible). ``train.fit_spread`` picks the ratio on held-out
tracks, off (the paper's K most similar) being one point of its grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Spread:
    """How the K futures of best-of-K are chosen (see the module docstring); saved in the model card."""

    enabled: bool = False  # False: the K most similar memories, the paper's
    pool_ratio: float = 1.0  # memories considered per candidate, >= 1 (unitless)

    def memories_read(self, k: int) -> int:
        """Memories to decode for ``k`` candidates: the pool of the last one (the first is the
        selection's future), at least k - 1."""
        if not self.enabled:
            return k
        return max(k - 1, math.ceil(self.pool_ratio * k - 1e-9) - 1)


def spread_candidates(first: np.ndarray, memories: np.ndarray, k: int, pool_ratio: float) -> np.ndarray:
    """(N, k, F, D) futures: ``first`` (N, F, D), then k - 1 of ``memories`` (N, M, F, D, most
    similar first, M >= k - 1), each the farthest by end point (metres) from those taken, within
    its growing pool of the most similar."""
    n, m = memories.shape[:2]
    if k < 1 or m < k - 1:
        raise ValueError(f"{k} spread candidates need at least {k - 1} memories, got {m}")
    rows = np.arange(n)
    ends = memories[:, :, -1]  # (N, M, D)
    nearest_taken = np.linalg.norm(ends - first[:, None, -1], axis=-1)  # (N, M) m
    taken = np.zeros((n, m), bool)
    out = [first]
    for j in range(1, k):
        pool = min(m, max(j, math.ceil(pool_ratio * (j + 1) - 1e-9) - 1))
        score = np.where(taken[:, :pool], -1.0, nearest_taken[:, :pool])  # a taken one never again
        pick = score.argmax(axis=1)
        taken[rows, pick] = True
        out.append(memories[rows, pick])
        nearest_taken = np.minimum(nearest_taken, np.linalg.norm(ends - ends[rows, pick][:, None], axis=-1))
    return np.stack(out, axis=1)
