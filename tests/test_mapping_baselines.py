"""The removal baselines written from their papers (ERASOR, Removert) on the ray-cast scene."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_scene import sweep

from rugslam.geometry import voxel_keys
from rugslam.mapping.baselines.erasor import erasor
from rugslam.mapping.baselines.removert import removert
from rugslam.mapping.static_map import StaticMap


@pytest.fixture(scope="module")
def scene():
    sweeps = [sweep(k) for k in range(30)]
    grid = StaticMap(0.2)
    for s in sweeps:
        grid.add(s.points)
    keys, slots = grid.index.items()
    centroids = grid._sums[slots] / grid._counts[slots, None]
    # a voxel is the walker's when any walker point fell in it
    walker = np.isin(keys, np.unique(np.concatenate([voxel_keys(s.points[s.dynamic], 0.2) for s in sweeps])))
    return centroids, walker, [(s.points, s.T_map_lidar) for s in sweeps]


@pytest.mark.parametrize("method", [erasor, removert])
def test_baseline_removes_the_walker_rather_than_the_scene(scene, method):
    centroids, walker, views = scene
    dynamic = method(centroids, views)
    assert dynamic.shape == walker.shape
    assert dynamic[walker].mean() > 0.3  # a good part of the trail
    assert dynamic[walker].mean() > 3 * dynamic[~walker].mean()  # far more of it than of the scene
