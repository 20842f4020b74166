"""Ground segmentation on constructed rugged terrain: a 35 deg ramp, a ditch, a bump, and objects on it."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.config import DetectionConfig
from rugslam.objects.detection.ground import GroundError, LocalGround, lower_envelope, make_ground


def terrain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height (m): a 35 deg ramp for x in [8, 12] m, a 1 m deep ditch along y = -6, a 0.8 m bump."""
    ramp = np.clip(x - 8.0, 0.0, 4.0) * np.tan(np.radians(35.0))
    ditch = -1.0 * np.exp(-((y + 6.0) ** 2) / (2 * 1.0**2))
    bump = 0.8 * np.exp(-((x + 8.0) ** 2 + (y - 5.0) ** 2) / (2 * 1.5**2))
    return ramp + ditch + bump


def scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (N, 3) of ground (denser near the sensor, as a spinning lidar sees it) and objects.

    The sensor sits 1 m above the terrain at the origin. Objects: upright boxes (people, bushes,
    trunks) standing on the terrain, their sampled surfaces only. Returns points, is-ground, slope (deg).
    """
    rng = np.random.default_rng(seed)
    r = 1.5 + 33.0 * rng.random(60000) ** 2
    a = rng.uniform(-np.pi, np.pi, len(r))
    gx, gy = r * np.cos(a), r * np.sin(a)
    gz = terrain(gx, gy) + rng.normal(0, 0.02, len(r))
    parts = [np.column_stack([gx, gy, gz])]
    for _ in range(40):
        cx, cy = rng.uniform(-25, 25, 2)
        if np.hypot(cx, cy) < 3:
            continue
        w, h = rng.uniform(0.3, 1.2), rng.uniform(0.6, 2.0)
        m = 400
        px = cx + rng.uniform(-w / 2, w / 2, m)
        py = cy + rng.uniform(-w / 2, w / 2, m)
        side = rng.integers(0, 2, m).astype(bool)  # half on the faces, half in the volume
        px = np.where(side, cx + np.sign(rng.normal(size=m)) * w / 2, px)
        pz = terrain(px, py) + rng.uniform(0.25, h, m)
        parts.append(np.column_stack([px, py, pz]))
    xyz = np.concatenate(parts)
    is_ground = np.zeros(len(xyz), bool)
    is_ground[: len(r)] = True
    eps = 1e-3
    dzdx = (terrain(xyz[:, 0] + eps, xyz[:, 1]) - terrain(xyz[:, 0] - eps, xyz[:, 1])) / (2 * eps)
    dzdy = (terrain(xyz[:, 0], xyz[:, 1] + eps) - terrain(xyz[:, 0], xyz[:, 1] - eps)) / (2 * eps)
    slope = np.degrees(np.arctan(np.hypot(dzdx, dzdy)))
    xyz[:, 2] -= 1.0  # the sensor frame: origin 1 m above the ground under it
    return xyz, is_ground, slope


def precision_recall(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    tp = np.sum(pred & truth)
    return tp / max(np.sum(pred), 1), tp / max(np.sum(truth), 1)


def test_local_ground_holds_on_ramp_ditch_and_bump():
    xyz, truth, slope = scene()
    result = LocalGround(DetectionConfig()).segment(xyz)
    p, r = precision_recall(result.ground, truth)
    assert p > 0.97 and r > 0.97, (p, r)
    steep = slope > 20
    assert steep.sum() > 1000
    ps, rs = precision_recall(result.ground[steep], truth[steep])
    # measured 0.99 / 0.89: the ramp's kinks (where the slope jumps 0 -> 35 deg) are cut a little
    assert ps > 0.95 and rs > 0.85, (ps, rs)
    # heights above the ground: objects' points stand up to 2 m above it, ground points near 0
    assert np.median(np.abs(result.height[truth])) < 0.03
    assert np.median(result.height[~truth]) > 0.5


def test_points_off_the_grid_are_not_ground():
    cfg = DetectionConfig(ground_range_m=10.0)
    xyz = np.array([[0.0, 3.0, -1.0], [50.0, 0.0, -1.0]])
    result = LocalGround(cfg).segment(xyz)
    assert result.ground.tolist() == [True, False]
    assert np.isinf(result.height[1])


def test_lower_envelope_bounds_the_rise_and_fills_holes():
    z = np.full((5, 5), np.inf)
    z[2, 2] = 0.0
    z[2, 3] = 5.0  # a canopy seen without the ground under it
    env = lower_envelope(z, 0.5, 1.0, rounds=4)
    assert env[2, 2] == 0.0
    assert env[2, 3] == pytest.approx(0.5)  # cut to one cell's rise at 45 deg
    assert env[0, 2] == pytest.approx(1.0)  # an empty cell two cells away gets two cells' rise


def test_patchwork_missing_or_present():
    cfg = DetectionConfig(ground_method="patchwork")
    try:
        import pypatchworkpp  # noqa: F401
    except ImportError:
        with pytest.raises(GroundError, match="pip install"):
            make_ground(cfg)
        return
    xyz, truth, _ = scene(1)
    p, r = precision_recall(make_ground(cfg).segment(xyz).ground, truth)
    assert p > 0.8 and r > 0.5, (p, r)  # the baseline works; ours is the one held to a bound
