"""The camera detector's training tool: crowd and near variants keep the camera, rolled boxes cover what
they box, targets put each object's peak, size and offset at its centre cell."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "tools"))
import train_camera_detector as tcd  # noqa: E402
from train_cluster_classifier import CROWD_PERSONS, CROWD_TROLLEYS, crowd_scenario  # noqa: E402


def test_crowd_variant_keeps_the_camera_only_when_asked():
    lidar_only, with_camera = crowd_scenario("sim03"), crowd_scenario("sim03", camera=True)
    assert not lidar_only.sensors.camera.enabled and with_camera.sensors.camera.enabled
    for crowd in (lidar_only, with_camera):
        assert crowd.name == "crowd03" and crowd.seed == 103
        assert (crowd.actors.persons, crowd.actors.trolleys) == (CROWD_PERSONS, CROWD_TROLLEYS)
    assert tcd.training_scenario("crowd03") == with_camera
    assert tcd.training_scenario("sim03").actors.persons == 3
    near = tcd.training_scenario("near03")
    assert near.name == "near03" and near.seed == 103 and near.sensors.camera.enabled
    actors = (near.actors.persons, near.actors.trolleys, tuple(near.actors.spread_m))
    assert actors == tcd.NEAR_ACTORS
    assert near.terrain == with_camera.terrain and near.vegetation == with_camera.vegetation


@pytest.mark.parametrize("seed", range(6))
def test_augmented_boxes_cover_their_object(seed, monkeypatch):
    """A white rectangle on black, rolled / zoomed / flipped: its box still holds every bright
    pixel (the box of the rolled corners), and is not much larger than the rolled rectangle."""
    monkeypatch.setattr(tcd, "ROLL_PROBABILITY", 1.0)
    rgb = np.zeros((240, 320, 3), np.uint8)
    rgb[90:150, 140:170] = 255  # a 30 x 60 px upright "pedestrian"
    boxes = np.array([[0, 140, 90, 169, 149]], np.float64)
    x, out = tcd.augment(rgb, boxes, np.random.default_rng(seed))
    assert x.shape == (3, 240, 320) and len(out) == 1
    bright = x.max(axis=0) > 0.5
    v, u = np.nonzero(bright)
    _, u0, v0, u1, v1 = out[0]
    # bilinear warping smears edges by a pixel
    assert u.min() >= u0 - 1.5 and u.max() <= u1 + 1.5 and v.min() >= v0 - 1.5 and v.max() <= v1 + 1.5
    # a rolled rectangle fills at least half of its bounding box (a 2:1 one at 25 deg: ~0.6)
    assert bright.sum() >= 0.45 * (u1 - u0) * (v1 - v0)


def test_targets_peak_at_the_centre_cell_with_log_size_and_offset():
    boxes = np.array([[1, 40.0, 20.0, 60.0, 60.0]])  # a trolley 20 x 40 px, centre (50, 40) px
    heat, size, offset, mask = tcd.targets(boxes, 60, 80)
    iy, ix = 10, 12  # centre (12.5, 10) cells
    assert heat[1, iy, ix] == 1.0 and heat[0].max() == 0.0 and heat[1].sum() > 1.0
    assert mask.sum() == 1.0 and mask[iy, ix] == 1.0
    np.testing.assert_allclose(size[:, iy, ix], np.log([5.0, 10.0]), rtol=1e-6)
    np.testing.assert_allclose(offset[:, iy, ix], [0.5, 0.0], atol=1e-6)
