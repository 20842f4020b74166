"""Clusters and their boxes on constructed scenes: a box-shaped object must come back exact."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.objects.detection.clusters import (
    N_FEATURES,
    cluster_features,
    cluster_point_sets,
    cluster_points,
    voxel_components,
)
from rugslam.objects.detection.lidar import ceiling_tangent, complete_boxes, complete_heights


def box_surface(centre, size, yaw, n=3000, seed=0, top_and_sides=True) -> np.ndarray:
    """Points (n, 3) on the four sides and the top of an upright box standing at z = 0."""
    rng = np.random.default_rng(seed)
    l, w, h = size
    u = rng.uniform(-0.5, 0.5, (n, 3)) * [l, w, h]
    face = rng.integers(0, 5 if top_and_sides else 4, n)
    u[face == 0, 0], u[face == 1, 0] = l / 2, -l / 2
    u[face == 2, 1], u[face == 3, 1] = w / 2, -w / 2
    u[face == 4, 2] = h / 2
    u[:, 2] += h / 2
    c, s = np.cos(yaw), np.sin(yaw)
    xy = u[:, :2] @ np.array([[c, s], [-s, c]])
    return np.column_stack([xy + centre[:2], u[:, 2]])


def wrap_half_pi(a: float) -> float:
    """Angle difference modulo pi (a box's yaw and yaw + pi are the same box)."""
    return (a + np.pi / 2) % np.pi - np.pi / 2


@pytest.mark.parametrize("yaw", [0.0, 0.3, 1.2, -0.7])
def test_fitted_box_is_exact_for_a_box_shaped_cluster(yaw):
    centre, size = np.array([6.0, -3.0]), (1.2, 0.7, 1.0)
    xyz = box_surface(centre, size, yaw)
    height = xyz[:, 2].copy()  # flat ground at z = 0
    keep = height >= 0.1
    clusters, _ = cluster_points(xyz[keep], height[keep], 0.2, 5)
    assert len(clusters) == 1
    x, y, z, fit_yaw, l, w, h = clusters.boxes[0]
    assert np.hypot(x - centre[0], y - centre[1]) < 0.02
    assert abs(wrap_half_pi(fit_yaw - yaw)) < np.radians(0.6)
    assert abs(l - 1.2) < 0.02 and abs(w - 0.7) < 0.02
    assert abs(h - 1.0) < 0.02 and abs(z - 0.5) < 0.02  # from the ground to the top
    assert clusters.ground_z[0] == pytest.approx(0.0, abs=1e-9)


def test_length_is_the_longer_side():
    xyz = box_surface(np.array([3.0, 3.0]), (0.4, 1.5, 1.0), 0.2)  # wider than long
    clusters, _ = cluster_points(xyz, xyz[:, 2], 0.2, 5)
    _, _, _, yaw, l, w, _ = clusters.boxes[0]
    assert l == pytest.approx(1.5, abs=0.02) and w == pytest.approx(0.4, abs=0.02)
    assert abs(wrap_half_pi(yaw - (0.2 + np.pi / 2))) < np.radians(0.6)


def test_separate_objects_are_separate_clusters_and_small_ones_dropped():
    a = box_surface(np.array([5.0, 0.0]), (0.6, 0.4, 1.7), 0.0, seed=1)
    b = box_surface(np.array([5.0, 0.9]), (0.6, 0.4, 1.7), 0.0, seed=2)  # a 0.5 m gap
    speck = np.array([[20.0, 20.0, 0.5], [20.05, 20.0, 0.5]])  # 2 points < min_points
    xyz = np.vstack([a, b, speck])
    clusters, order = cluster_points(xyz, xyz[:, 2], 0.2, 5)
    assert len(clusters) == 2
    assert (clusters.labels[-2:] == -1).all()
    assert (
        len(set(clusters.labels[: len(a)])) == 1 and len(set(clusters.labels[len(a) : len(a) + len(b)])) == 1
    )
    feats = cluster_features(xyz, xyz[:, 2], order, clusters, 2.5)
    assert feats.shape == (2, N_FEATURES) and np.isfinite(feats).all()


def test_voxel_components_join_diagonal_neighbours():
    # three voxels touching only at corners are one component; a fourth two voxels away is not
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [0.5, 0.5, 0.5], [1.1, 0.1, 0.1]])
    comp = voxel_components(pts, 0.2)
    assert comp[0] == comp[1] == comp[2] != comp[3]


def test_complete_boxes_grow_away_from_the_sensor():
    # a person seen from the front at 10 m: only a thin slice (0.6 x 0.05) of its depth is visible
    seen = np.array([[10.0, 0.0, 0.9, np.pi / 2, 0.6, 0.05, 1.75]])
    done = complete_boxes(seen, np.array([0.6, 0.35, 1.75]))[0]
    assert done[4] == pytest.approx(0.6) and done[5] == pytest.approx(0.35)
    assert done[0] == pytest.approx(10.0 + 0.15)  # the hidden 0.3 m lies behind the visible face
    assert done[1] == pytest.approx(0.0, abs=1e-9)


def test_complete_heights_grow_down_from_the_top_unless_the_top_is_at_the_highest_beam():
    # a person at 15 m whose legs a bush hides: 0.7 m of it seen, top at 0.75 m above the sensor
    # (its ground 1 m below); another at 2 m whose head is above the highest beam (tan 0.27)
    boxes = np.array(
        [
            [15.0, 0.0, 0.40, 0.0, 0.6, 0.35, 0.70],  # spans 0.05 .. 0.75
            [2.0, 0.0, -0.2, 0.0, 0.6, 0.35, 1.56],  # spans -0.98 .. 0.58, the beam reaches 0.54
            [8.0, 3.0, -0.1, 0.0, 0.6, 0.35, 1.9],  # taller than the prior: unchanged
        ]
    )
    done = complete_heights(boxes, 1.75, ceiling_tan=0.27)
    np.testing.assert_allclose(done[:, 6], [1.75, 1.75, 1.9])
    np.testing.assert_allclose(done[0, 2] + done[0, 6] / 2, 0.75)  # top kept, floor down to -1.0
    np.testing.assert_allclose(done[1, 2] - done[1, 6] / 2, -0.98)  # floor kept, top up
    np.testing.assert_array_equal(done[2], boxes[2])
    np.testing.assert_array_equal(done[:, :2], boxes[:, :2])
    # without a known ceiling every short box grows down
    assert complete_heights(boxes, 1.75, None)[1, 2] + 1.75 / 2 == pytest.approx(0.58)


def test_ceiling_tangent_is_the_highest_elevation_beyond_2_m():
    xyz = np.array([[10.0, 0.0, 2.0], [0.0, 5.0, 0.5], [1.0, 0.0, 3.0]])  # the last is within 2 m
    assert ceiling_tangent(xyz) == pytest.approx(0.2)
    assert ceiling_tangent(xyz[2:]) is None


def test_point_sets_are_in_the_box_frame_and_thin_or_repeat_points():
    yaw, size = 0.8, (1.2, 0.7, 1.0)
    big = box_surface(np.array([6.0, -3.0]), size, yaw, n=2000, seed=3)
    small = box_surface(np.array([-5.0, 4.0]), (0.3, 0.3, 0.5), 0.0, n=12, seed=4)
    xyz = np.vstack([big, small])
    clusters, order = cluster_points(xyz, xyz[:, 2], 0.2, 5)
    assert len(clusters) == 2
    sets = cluster_point_sets(xyz, xyz[:, 2], order, clusters, np.arange(2), 32)
    assert sets.shape == (2, 32, 3) and sets.dtype == np.float32
    first = int(np.argmax(clusters.counts))
    # the box-shaped cluster: along / across its box within half its length / width, height kept
    along, across, h = sets[first].T
    fit_l, fit_w = clusters.boxes[first, 4:6]  # the fitted box: within 0.02 m of the true one
    assert abs(fit_l - 1.2) < 0.02 and abs(fit_w - 0.7) < 0.02
    assert np.abs(along).max() <= fit_l / 2 + 1e-4 and np.abs(across).max() <= fit_w / 2 + 1e-4
    assert np.abs(along).max() > 0.45  # the thinned set still spans the box
    assert h.min() >= 0 and h.max() <= 1.0 + 1e-6
    # the 12-point cluster repeats its own points: every point at least twice, none invented
    rows = {tuple(r) for r in sets[1 - first].round(5)}
    assert len(rows) == clusters.counts[1 - first] == 12
    assert cluster_point_sets(xyz, xyz[:, 2], order, clusters, np.zeros(0, int), 32).shape == (0, 32, 3)
