"""Planar routes parametrised by arc length, and smooth speed profiles along them.

A :class:`Route` is a C2 cubic spline through random waypoints, reparametrised by arc length
(a dense table maps arc length to the spline parameter), so position and heading are smooth
functions of the distance travelled. A :class:`SpeedProfile` is a sequence of cruise speeds
(0 = a stop) joined by raised-cosine ramps; its distance is the exact integral of its speed.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

#: Spline samples per metre of chord for the arc-length table.
_TABLE_PER_M = 20


class Route:
    """A smooth planar curve in ``map`` through ``waypoints`` (K, 2), metres."""

    def __init__(self, waypoints: np.ndarray):
        waypoints = np.asarray(waypoints, dtype=np.float64)
        chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))]
        self._spline = CubicSpline(chord, waypoints, bc_type="natural")
        u = np.linspace(0.0, chord[-1], int(chord[-1] * _TABLE_PER_M) + 2)
        speed = np.linalg.norm(self._spline(u, 1), axis=1)
        self._u = u
        self._s = np.r_[0.0, np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(u))]
        self.waypoints = waypoints
        self.length_m = float(self._s[-1])

    def _param(self, s: np.ndarray) -> np.ndarray:
        return np.interp(np.clip(s, 0.0, self.length_m), self._s, self._u)

    def point(self, s: np.ndarray) -> np.ndarray:
        """Position (N, 2) at arc lengths s (N,), metres; clamped to the route's ends."""
        return self._spline(self._param(np.asarray(s, dtype=np.float64)))

    def heading(self, s: np.ndarray) -> np.ndarray:
        """Heading (N,) rad of the tangent at arc lengths s, from +x counter-clockwise."""
        d = self._spline(self._param(np.asarray(s, dtype=np.float64)), 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def samples(self, spacing_m: float = 0.5) -> np.ndarray:
        """Points every ``spacing_m`` along the route, (N, 2)."""
        return self.point(np.arange(0.0, self.length_m + spacing_m, spacing_m))


class SpeedProfile:
    """Speed (m/s) over time (s): segment j starts at ``starts[j]`` and ramps to ``speeds[j]``.

    The ramp from the previous speed lasts ``ramp_s`` and is a raised cosine, so speed is C1
    and distance C2. Before the first segment the speed is 0; after the last it holds.
    """

    def __init__(self, starts: np.ndarray, speeds: np.ndarray, ramp_s: float):
        self.starts = np.asarray(starts, dtype=np.float64)
        self.speeds = np.asarray(speeds, dtype=np.float64)
        self.ramp_s = float(ramp_s)
        if np.any(np.diff(self.starts) < self.ramp_s):
            raise ValueError("speed segments must be at least one ramp long")
        self._previous = np.r_[0.0, self.speeds[:-1]]
        durations = np.diff(self.starts)
        covered = (
            self.ramp_s * (self._previous[:-1] + self.speeds[:-1]) / 2
            + (durations - self.ramp_s) * self.speeds[:-1]
        )
        self._distance_at_start = np.r_[0.0, np.cumsum(covered)]

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        j = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.starts) - 1)
        return j, np.maximum(t - self.starts[j], 0.0)

    def speed(self, t: np.ndarray) -> np.ndarray:
        """Speed (m/s) at times t (s)."""
        j, tau = self._locate(t)
        v0, v1 = self._previous[j], self.speeds[j]
        x = np.minimum(tau / self.ramp_s, 1.0)
        return v0 + (v1 - v0) * (1 - np.cos(np.pi * x)) / 2

    def distance(self, t: np.ndarray) -> np.ndarray:
        """Distance (m) travelled since the first segment started, at times t (s)."""
        j, tau = self._locate(t)
        v0, v1, T = self._previous[j], self.speeds[j], self.ramp_s
        in_ramp = np.minimum(tau, T)
        ramp = v0 * in_ramp + (v1 - v0) / 2 * (in_ramp - T / np.pi * np.sin(np.pi * in_ramp / T))
        return self._distance_at_start[j] + ramp + v1 * np.maximum(tau - T, 0.0)


def random_profile(
    rng: np.random.Generator,
    horizon_s: float,
    speed_mps: tuple[float, float],
    segment_s: tuple[float, float],
    stop_probability: float,
    stop_s: tuple[float, float],
    ramp_s: float,
) -> SpeedProfile:
    """Cruise segments with occasional stops, from t = 0 (at rest) to past ``horizon_s``.

    Draws are sequential, so the profile for a shorter horizon is a prefix of a longer one.
    """
    starts, speeds, t = [], [], 0.0
    while t <= horizon_s:
        stop = bool(starts) and rng.random() < stop_probability  # never start with a stop
        starts.append(t)
        speeds.append(0.0 if stop else rng.uniform(*speed_mps))
        t += max(rng.uniform(*(stop_s if stop else segment_s)), ramp_s)
    return SpeedProfile(np.array(starts), np.array(speeds), ramp_s)


def random_route(
    rng: np.random.Generator,
    start: np.ndarray,
    heading: float,
    length_m: float,
    spacing_m: float,
    turn_std_rad: float,
    half_size_m: float,
    anchor: Route | None = None,
    spread_m: tuple[float, float] = (0.0, 0.0),
) -> Route:
    """A random walk of waypoints, steered back inside the square and, with ``anchor``, near it.

    Each step turns by a Gaussian angle; near the edge (or farther than ``spread_m[1]`` from
    the anchor route) the heading is pulled towards the centre (or the anchor).
    """
    points = [np.asarray(start, dtype=np.float64)]
    margin = 0.8 * half_size_m
    anchor_points = anchor.samples(1.0) if anchor is not None else None
    n_steps = int(np.ceil(1.15 * length_m / spacing_m)) + 2  # the spline is a bit longer than the chords
    for _ in range(n_steps):
        heading += rng.normal(0.0, turn_std_rad)
        p = points[-1]
        pull = None
        if np.abs(p).max() > margin:
            pull = -p
        elif anchor_points is not None:
            d = np.linalg.norm(anchor_points - p, axis=1)
            if d.min() > spread_m[1]:
                pull = anchor_points[np.argmin(d)] - p
        if pull is not None:
            wanted = np.arctan2(pull[1], pull[0])
            heading += 0.5 * np.angle(np.exp(1j * (wanted - heading)))
        points.append(p + spacing_m * np.array([np.cos(heading), np.sin(heading)]))
    route = Route(np.array(points))
    if route.length_m < length_m:
        raise ValueError("random route came out shorter than asked")
    return route
