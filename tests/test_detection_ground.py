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


def standing_person(centre_xy: tuple[float, float], ground_z: float, step_m: float) -> np.ndarray:
    """Points (M, 3) of a person's surface (0.35 x 0.6 m, 1.75 m tall) standing at ``ground_z``:
    the side facing the sensor at the origin, sampled every ``step_m`` (a lidar's rings and columns)."""
    cx, cy = centre_xy
    r = np.hypot(cx, cy)
    u, v = np.array([cx, cy]) / r, np.array([-cy, cx]) / r  # towards the sensor's far side, across
    across = np.arange(-0.3, 0.3 + 1e-9, step_m)
    up = np.arange(0.0, 1.75 + 1e-9, step_m)
    a, h = np.meshgrid(across, up)
    xy = np.array([cx, cy]) - 0.175 * u + a.ravel()[:, None] * v
    return np.column_stack([xy, ground_z + h.ravel()])


def test_leg_points_do_not_lift_the_cell_plane():
    """A near person on dense ground: its points right above its feet must not seed the cell's plane."""
    rng = np.random.default_rng(3)
    g = rng.uniform(-12.0, 12.0, (40000, 2))
    ground = np.column_stack([g, np.full(len(g), -1.0) + rng.normal(0, 0.01, len(g))])
    person = standing_person((8.1, 0.1), -1.0, 0.04)
    xyz = np.concatenate([ground, person])
    truth_h = person[:, 2] + 1.0
    for seeds, expect_kept in ((False, False), (True, True)):  # the default: False (opt-in)
        res = LocalGround(DetectionConfig(ground_slope_seeds=seeds, ground_fill_m=0.0)).segment(xyz)
        h = res.height[len(ground) :]
        tall = truth_h >= 0.25  # points a detector needs: they stand clear of any ground threshold
        kept = np.mean(~res.ground[len(ground) :][tall] & (h[tall] >= 0.1))
        # measured: 0.84 without (the plane through feet and legs sits 0.34 m up), 1.00 with
        assert (kept > 0.98) == expect_kept, (seeds, kept)
    # the feet's lowest 0.27 m still seed the plane: heights come out 0.11 m short (was 0.34)
    assert np.median(np.abs(h - truth_h)) < 0.15
    assert np.mean(res.ground[: len(ground)]) > 0.99


def test_far_person_on_a_slope_borrows_the_ground_beside_it():
    """At 20 m the lidar's ground rings lie metres apart and the person hides the ring at its feet:
    the cells under it hold only its own points. They take the plane of the ring cells beside it."""
    slope = np.tan(np.radians(15.0))

    def z_of(x: np.ndarray) -> np.ndarray:
        return -1.0 + slope * (x - 2.0)

    rings = []
    for r in (16.5, 18.0, 20.0, 22.5, 25.5):  # ranges where successive rings meet the ground
        a = np.arange(-0.4, 0.4, 0.0035)  # 0.2 deg columns
        x, y = r * np.cos(a), r * np.sin(a)
        hidden = (r == 20.0) & (np.abs(y) < 0.45)  # behind the person (and its own feet)
        rings.append(np.column_stack([x, y, z_of(x)])[~hidden])
    ground = np.concatenate(rings)
    person = standing_person((20.0, 0.0), z_of(np.array(20.0)), 0.07)
    person = person[person[:, 2] - z_of(person[:, 0]) >= 0.3]  # its lowest 0.3 m hidden by grass
    xyz = np.concatenate([ground, person])
    truth_h = person[:, 2] - z_of(person[:, 0])
    off = DetectionConfig(ground_slope_seeds=True, ground_fill_m=0.0)
    on = DetectionConfig(ground_slope_seeds=True, ground_fill_m=1.5)  # tools/configs/ground_fill.yaml
    for cfg, expect_kept in ((off, False), (on, True)):
        res = LocalGround(cfg).segment(xyz)
        h = res.height[len(ground) :]
        ok = ~res.ground[len(ground) :] & (np.abs(h - truth_h) < 0.1)
        # without: the person's lowest returns are its cells' ground, all its heights 0.3 m short
        assert (np.mean(ok) > 0.95) == expect_kept, (cfg.ground_fill_m, np.mean(ok))
    assert np.mean(res.ground[: len(ground)]) > 0.99


def test_ground_refinements_are_opt_in():
    """The defaults keep the ground the shipped MLP was trained on (the refined ground scored worse
    end to end on a held-out training scenario); tools/configs/ground_fill.yaml turns both on."""
    from pathlib import Path

    from rugslam.config import load_config

    cfg = DetectionConfig()
    assert not cfg.ground_slope_seeds and cfg.ground_fill_m == 0.0
    on = load_config(Path(__file__).parents[1] / "tools/configs/ground_fill.yaml").detection
    assert on.ground_slope_seeds and on.ground_fill_m == 1.5
