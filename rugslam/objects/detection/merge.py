"""Rejoin an object that the voxel clustering split in two: merge hypotheses, kept if the classifier agrees.

A lidar sees a trolley from the front as its basket and, 0.8 m behind and above it, the top of
its handle: two clusters that do not touch. A far person is cut where the beams are farther
apart than a voxel. Each pair of clusters whose boxes' centres lie within ``max_distance_m``
(m, bird's-eye view) and whose union still fits an actor-sized box (``max_size_m``: length,
width, height) is a hypothesis. Its union is boxed and classified like any cluster; it
replaces its two parts when it is called person or trolley at ``min_score`` or more and with
a higher probability of that class than either part had. Best hypotheses first, each cluster
in one merge at most. Pairs only: each hypothesis costs a classification, and two parts are
what the analysis found (``tools/analyse_detection_errors.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rugslam.objects.detection.clusters import Clusters, clusters_of, fit_boxes

#: (order, clusters, which) -> (len(which), K) class probabilities of clusters ``which`` of the
#: clusters whose points are ``xyz[order]`` in runs (the detector's classifier on them).
Classify = Callable[[np.ndarray, Clusters, np.ndarray], np.ndarray]


@dataclass
class Merged:
    """Clusters after merging: boxes, probabilities, counts and the point labels, renumbered."""

    boxes: np.ndarray  # (C', 7)
    probs: np.ndarray  # (C', K)
    counts: np.ndarray  # (C',)
    labels: np.ndarray  # (M,) cluster of each clustered point, -1 none
    n_merged: int


def _corner_union_sizes(boxes: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P, 3) length, width, height of the min-area box around both boxes' corners, per pair."""
    c, s = np.cos(boxes[:, 3]), np.sin(boxes[:, 3])
    signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], float) / 2
    du = signs[None, :, 0] * boxes[:, 4:5]  # (C, 4) along
    dw = signs[None, :, 1] * boxes[:, 5:6]  # across
    cx = boxes[:, 0:1] + du * c[:, None] - dw * s[:, None]
    cy = boxes[:, 1:2] + du * s[:, None] + dw * c[:, None]
    corners = np.stack([cx, cy], axis=-1)  # (C, 4, 2)
    pts = np.concatenate([corners[a], corners[b]], axis=1).reshape(-1, 2)  # (P * 8, 2)
    bottom = np.minimum(boxes[a, 2] - boxes[a, 6] / 2, boxes[b, 2] - boxes[b, 6] / 2)
    top = np.maximum(boxes[a, 2] + boxes[a, 6] / 2, boxes[b, 2] + boxes[b, 6] / 2)
    xyz = np.column_stack([pts, np.repeat(top, 8)])
    fitted = fit_boxes(xyz, np.arange(0, len(xyz), 8), bottom)
    return fitted[:, 4:7]


def candidate_pairs(boxes: np.ndarray, max_distance_m: float, max_size_m: tuple[float, float, float]):
    """(a, b) index arrays, a < b, of cluster pairs close enough whose union may fit ``max_size_m``."""
    size = np.asarray(max_size_m, float)
    fits = (boxes[:, 4] <= size[0]) & (boxes[:, 5] <= size[1]) & (boxes[:, 6] <= size[2])
    small = np.flatnonzero(fits)
    if len(small) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.linalg.norm(boxes[small, None, :2] - boxes[None, small, :2], axis=-1)
    i, j = np.nonzero(np.triu(d <= max_distance_m, k=1))
    a, b = small[i], small[j]
    if len(a) == 0:
        return a, b
    union = _corner_union_sizes(boxes, a, b)  # the corners' box bounds the points' box from above...
    # ...so only a pair whose corners already fit is sure to fit; a near miss is checked on its points
    ok = np.all(union <= size * 1.25, axis=1)
    return a[ok], b[ok]


def merge_split_clusters(
    xyz: np.ndarray,
    height: np.ndarray,
    order: np.ndarray,
    clusters: Clusters,
    probs: np.ndarray,
    classify: Classify,
    actor_classes: list[int],
    min_score: float,
    max_distance_m: float,
    max_size_m: tuple[float, float, float],
) -> Merged:
    """Merge split clusters (see the module doc). ``probs`` (C, K) are the parts' probabilities
    (columns ``actor_classes`` the person and trolley ones); ``classify`` classifies hypotheses."""
    labels = clusters.labels.copy()
    a, b = candidate_pairs(clusters.boxes, max_distance_m, max_size_m)
    unchanged = Merged(clusters.boxes, probs, clusters.counts, labels, 0)
    if len(a) == 0:
        return unchanged
    starts = np.concatenate([[0], np.cumsum(clusters.counts)[:-1]])
    na, nb = clusters.counts[a], clusters.counts[b]
    # the hypotheses' points: part a's run of ``order``, then part b's
    run_starts = np.column_stack([starts[a], starts[b]]).ravel()
    run_lengths = np.column_stack([na, nb]).ravel()
    offsets = np.repeat(run_starts - np.concatenate([[0], np.cumsum(run_lengths)[:-1]]), run_lengths)
    hyp_order = order[np.arange(run_lengths.sum()) + offsets]
    hyp = clusters_of(xyz, height, labels, hyp_order, na + nb)
    size = np.asarray(max_size_m, float)
    fits = np.all(hyp.boxes[:, 4:7] <= size, axis=1)
    hyp_probs = np.zeros((len(a), probs.shape[1]))
    if np.any(fits):
        hyp_probs[fits] = classify(hyp_order, hyp, np.flatnonzero(fits))
    actors = np.asarray(actor_classes)
    best = actors[np.argmax(hyp_probs[:, actors], axis=1)]
    score = hyp_probs[np.arange(len(a)), best]
    is_best = np.argmax(hyp_probs, axis=1) == best
    better = score > np.maximum(probs[a, best], probs[b, best])
    good = np.flatnonzero(fits & is_best & (score >= min_score) & better)
    used = np.zeros(len(clusters), bool)
    boxes, new_probs, counts = clusters.boxes.copy(), probs.copy(), clusters.counts.copy()
    absorbed = np.arange(len(clusters))  # cluster each cluster's points go to
    n = 0
    for h in good[np.argsort(-score[good], kind="stable")]:  # a few per sweep
        if used[a[h]] or used[b[h]]:
            continue
        used[a[h]] = used[b[h]] = True
        boxes[a[h]], new_probs[a[h]], counts[a[h]] = hyp.boxes[h], hyp_probs[h], na[h] + nb[h]
        absorbed[b[h]] = a[h]
        n += 1
    if n == 0:
        return unchanged
    keep = absorbed == np.arange(len(clusters))
    renumber = np.cumsum(keep) - 1
    target = renumber[absorbed]
    labels = np.where(labels >= 0, target[np.maximum(labels, 0)], -1)
    return Merged(boxes[keep], new_probs[keep], counts[keep], labels, n)
