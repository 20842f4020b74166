"""The robot's motion: a smooth 6-DoF trajectory with exact derivatives.

The robot drives in the followed actor's footsteps, ``follow_distance_m`` of arc length
behind it. At spline knots (every ``knot_interval_s``) its heading is the route's tangent,
its roll and pitch those of the plane fitted to the terrain under its four wheels, and its
height the wheels' mean plus the base height. Cubic splines through the knots, plus an
analytic vibration (sums of sinusoids on z, roll and pitch), define the trajectory; every
derivative (velocity, acceleration, angular velocity and acceleration) is analytic, so the
IMU generated from it integrates back to the poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from rugslam.sim.actors import Actor
from rugslam.sim.rotations import body_rates, body_rates_dot, rot_zyx, transform
from rugslam.sim.scenario import RobotSpec
from rugslam.sim.terrain import Terrain

#: Sinusoids summed per vibrating axis.
_VIBRATION_TONES = 3


@dataclass
class MotionState:
    """A rigid body's motion at N times: everything in map except the body-frame rates."""

    t: np.ndarray  # (N,) s
    position: np.ndarray  # (N, 3) m
    velocity: np.ndarray  # (N, 3) m/s
    acceleration: np.ndarray  # (N, 3) m/s^2
    rotation: np.ndarray  # (N, 3, 3) R_map_body
    angular_velocity: np.ndarray  # (N, 3) rad/s, body frame
    angular_acceleration: np.ndarray  # (N, 3) rad/s^2, body frame

    def poses(self) -> np.ndarray:
        """(N, 4, 4) T_map_body."""
        return transform(self.position, self.rotation)

    def offset(self, T_body_sensor: np.ndarray) -> MotionState:
        """The motion of a frame rigidly attached at ``T_body_sensor`` (rates in its own frame)."""
        r = T_body_sensor[:3, 3]
        R_bs = T_body_sensor[:3, :3]
        w, alpha = self.angular_velocity, self.angular_acceleration
        lever_v = np.cross(w, r)
        lever_a = np.cross(alpha, r) + np.cross(w, lever_v)
        return MotionState(
            t=self.t,
            position=self.position + self.rotation @ r,
            velocity=self.velocity + np.einsum("nij,nj->ni", self.rotation, lever_v),
            acceleration=self.acceleration + np.einsum("nij,nj->ni", self.rotation, lever_a),
            rotation=self.rotation @ R_bs,
            angular_velocity=w @ R_bs,  # R_bs^T w for each row
            angular_acceleration=alpha @ R_bs,
        )


class Vibration:
    """Small analytic oscillations of z (m), roll and pitch (rad): sums of sinusoids."""

    def __init__(self, spec: RobotSpec, rng: np.random.Generator):
        amplitude = np.array([spec.vibration_z_m, *np.radians([spec.vibration_rp_deg] * 2)])
        weights = rng.uniform(0.5, 1.0, (3, _VIBRATION_TONES))
        self._amp = amplitude[:, None] * weights / weights.sum(axis=1, keepdims=True)
        self._omega = 2 * np.pi * rng.uniform(*spec.vibration_hz, (3, _VIBRATION_TONES))
        self._phase = rng.uniform(0, 2 * np.pi, (3, _VIBRATION_TONES))

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """The ``order``-th time derivative of (z, roll, pitch) at times t (N,), (N, 3)."""
        arg = self._omega[None] * t[:, None, None] + self._phase[None] + order * np.pi / 2
        return (self._amp * self._omega**order * np.cos(arg)).sum(axis=2)


class RobotTrajectory:
    """T_map_base_link(t) and its derivatives: splines of position and Z-Y-X Euler angles."""

    def __init__(self, knot_t: np.ndarray, xyz: np.ndarray, rpy: np.ndarray, vibration: Vibration):
        self.knot_t = knot_t
        self._xyz = CubicSpline(knot_t, xyz)
        self._rpy = CubicSpline(knot_t, rpy)
        self._vibration = vibration

    def state(self, t: np.ndarray | float) -> MotionState:
        """Exact motion of base_link at times t (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        xyz = [self._xyz(t, k) for k in range(3)]
        rpy = [self._rpy(t, k) for k in range(3)]
        for k in range(3):
            vib = self._vibration(t, k)
            xyz[k][:, 2] += vib[:, 0]
            rpy[k][:, :2] += vib[:, 1:]
        return MotionState(
            t=t,
            position=xyz[0],
            velocity=xyz[1],
            acceleration=xyz[2],
            rotation=rot_zyx(rpy[0]),
            angular_velocity=body_rates(rpy[0], rpy[1]),
            angular_acceleration=body_rates_dot(*rpy),
        )

    def poses(self, t: np.ndarray | float) -> np.ndarray:
        """(N, 4, 4) T_map_base_link at times t (s)."""
        return self.state(t).poses()


def follow(
    leader: Actor, terrain: Terrain, spec: RobotSpec, t_end: float, rng: np.random.Generator
) -> RobotTrajectory:
    """A robot ``follow_distance_m`` behind ``leader`` on its route, over t in [-1, t_end + 1] s."""
    knot_t = np.arange(-1.0, t_end + 1.0 + spec.knot_interval_s, spec.knot_interval_s)
    s = np.maximum(leader.distance(knot_t) - spec.follow_distance_m, 0.0)
    xy = leader.route.point(s)
    yaw = np.unwrap(leader.route.heading(s))
    half_l, half_w = spec.footprint_m[0] / 2, spec.footprint_m[1] / 2
    c, si = np.cos(yaw), np.sin(yaw)

    def ground(dx: float, dy: float) -> np.ndarray:
        return terrain.height(xy[:, 0] + c * dx - si * dy, xy[:, 1] + si * dx + c * dy)

    fl, fr, rl, rr = (
        ground(half_l, half_w),
        ground(half_l, -half_w),
        ground(-half_l, half_w),
        ground(-half_l, -half_w),
    )
    slope_x = ((fl + fr) - (rl + rr)) / (2 * spec.footprint_m[0])  # rise per metre forward
    slope_y = ((fl + rl) - (fr + rr)) / (2 * spec.footprint_m[1])  # rise per metre to the left
    # body z = terrain normal (-slope_x, -slope_y, 1) in the heading frame: see rot_zyx
    pitch = -np.arctan(slope_x)
    roll = np.arcsin(slope_y / np.sqrt(1 + slope_x**2 + slope_y**2))
    z = (fl + fr + rl + rr) / 4 + spec.base_height_m
    return RobotTrajectory(knot_t, np.c_[xy, z], np.c_[roll, pitch, yaw], Vibration(spec, rng))
