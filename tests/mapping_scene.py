"""A small ray-cast scene for the mapping tests: ground, a wall, a tree coming into view, a walker.

A sensor 1 m above flat ground drives along +x at 2 m/s, sweeping 10 Hz with 31 beams
(-20..+10 deg) x 360 columns, each column fired at its own time, returns up to 15 m. Static:
the ground, a wall along y = 6 m, and a "tree" (0.8 x 0.8 x 3 m box) 17 m away at the start,
so it enters the range only after some sweeps (new static structure). Dynamic: a 0.5 x 0.5 x
1.7 m "person" walking across in front of the sensor along +y at 1.4 m/s. Points come in
``map`` at their own time (already deskewed), with per-point truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.types import Box3D, TrackedObject

PERIOD_NS = 100_000_000
SENSOR_SPEED = 2.0  # m/s along +x
MAX_RANGE = 15.0
WALL_Y = 6.0
BACK_X = 13.0
TREE = (np.array([12.5, -9.5, 1.5]), np.array([0.8, 0.8, 3.0]))
PERSON_SIZE = np.array([0.5, 0.5, 1.7])
PERSON_VEL = np.array([0.0, 1.4, 0.0])


def person_centre(t_s: np.ndarray | float) -> np.ndarray:
    t = np.asarray(t_s, float)
    return np.array([7.0, -3.5, 0.85]) + np.multiply.outer(t, PERSON_VEL)


def _ray_box(o: np.ndarray, d: np.ndarray, centre: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Distance along each ray (M,) to an axis-aligned box (inf where missed); o, d (M, 3)."""
    lo, hi = centre - size / 2, centre + size / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= np.maximum(tmin, 0)) & (tmin > 0), tmin, np.inf)


@dataclass
class SceneSweep:
    index: int
    stamp_ns: int
    points: np.ndarray  # (N, 3) map
    times_ns: np.ndarray  # (N,)
    dynamic: np.ndarray  # (N,) truth: on the person
    tree: np.ndarray  # (N,) truth: on the tree
    T_map_lidar: np.ndarray  # (4, 4) mid-sweep pose


def sweep(k: int, person: bool = True) -> SceneSweep:
    el = np.deg2rad(np.arange(-20, 11, 1.0))
    az = np.deg2rad(np.arange(0, 360, 1.0))
    A, E = np.meshgrid(az, el, indexing="ij")  # column-major firing: one column at a time
    A, E = A.ravel(), E.ravel()
    col = np.repeat(np.arange(len(az)), len(el))
    t = k * 0.1 + col / len(az) * 0.1
    o = np.column_stack([SENSOR_SPEED * t, np.zeros_like(t), np.ones_like(t)])
    d = np.column_stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)])
    with np.errstate(divide="ignore", invalid="ignore"):
        r_ground = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
        r_wall = np.where(d[:, 1] > 0, (WALL_Y - o[:, 1]) / d[:, 1], np.inf)
        r_back = np.where(d[:, 0] > 0, (BACK_X - o[:, 0]) / d[:, 0], np.inf)
        wall_z = o[:, 2] + r_wall * d[:, 2]
        back_z = o[:, 2] + r_back * d[:, 2]
    r_wall = np.where((wall_z >= 0) & (wall_z <= 3.0), r_wall, np.inf)
    r_back = np.minimum(r_wall, np.where((back_z >= 0) & (back_z <= 3.0), r_back, np.inf))
    r_tree = _ray_box(o, d, *TREE)
    r_person = _ray_box(o, d, person_centre(t), PERSON_SIZE) if person else np.full(len(t), np.inf)
    # the walker moves during a sweep: each ray meets the box at its own time (a row per ray)
    r = np.column_stack([r_ground, r_back, r_tree, r_person])
    which = np.argmin(r, axis=1)
    rng = r[np.arange(len(r)), which]
    hit = rng <= MAX_RANGE
    pts = o[hit] + d[hit] * rng[hit, None]
    times = (k * PERIOD_NS + np.round((t[hit] - k * 0.1) * 1e9)).astype(np.int64)
    T = np.eye(4)
    T[:3, 3] = [SENSOR_SPEED * (k + 0.5) * 0.1, 0.0, 1.0]
    return SceneSweep(k, k * PERIOD_NS, pts, times, which[hit] == 3, which[hit] == 2, T)


def person_track(k: int, track_id: int = 1) -> TrackedObject:
    """The person as a tracker reports it at sweep k's stamp (box and velocity in map)."""
    c = person_centre(k * 0.1)
    return TrackedObject(
        k * PERIOD_NS, track_id, 30, 1.0, Box3D(c, PERSON_SIZE.copy(), 0.0), PERSON_VEL.copy()
    )
