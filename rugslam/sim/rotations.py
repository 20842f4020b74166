"""Rotations the simulator's motion is written in: Z-Y-X Euler angles and their rates.

An attitude is ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (the body's axes in the parent frame).
Everything is vectorised over a leading axis of N samples. Angular velocity and acceleration
come out in the body frame, analytic in the Euler angles and their first two derivatives, so
the IMU sees exactly the motion the poses describe.
"""

from __future__ import annotations

import numpy as np


def rot_zyx(rpy: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw in rad -> (N, 3, 3) rotation matrices."""
    rpy = np.atleast_2d(np.asarray(rpy, dtype=np.float64))
    cr, cp, cy = np.cos(rpy.T)
    sr, sp, sy = np.sin(rpy.T)
    R = np.empty((rpy.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def rot_z(yaw: np.ndarray) -> np.ndarray:
    """(N,) yaw in rad -> (N, 3, 3) rotations about +z."""
    yaw = np.atleast_1d(np.asarray(yaw, dtype=np.float64))
    zeros = np.zeros_like(yaw)
    return rot_zyx(np.stack([zeros, zeros, yaw], axis=-1))


def body_rates(rpy: np.ndarray, rpy_dot: np.ndarray) -> np.ndarray:
    """Angular velocity in the body frame (rad/s) from Euler angles and their rates, (N, 3)."""
    r, p, _ = np.asarray(rpy, dtype=np.float64).T
    dr, dp, dy = np.asarray(rpy_dot, dtype=np.float64).T
    return np.stack(
        [
            dr - dy * np.sin(p),
            dp * np.cos(r) + dy * np.sin(r) * np.cos(p),
            -dp * np.sin(r) + dy * np.cos(r) * np.cos(p),
        ],
        axis=-1,
    )


def body_rates_dot(rpy: np.ndarray, rpy_dot: np.ndarray, rpy_ddot: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`body_rates` (rad/s^2, body frame), (N, 3)."""
    r, p, _ = np.asarray(rpy, dtype=np.float64).T
    dr, dp, dy = np.asarray(rpy_dot, dtype=np.float64).T
    ddr, ddp, ddy = np.asarray(rpy_ddot, dtype=np.float64).T
    sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
    return np.stack(
        [
            ddr - ddy * sp - dy * cp * dp,
            ddp * cr - dp * sr * dr + ddy * sr * cp + dy * (cr * dr * cp - sr * sp * dp),
            -ddp * sr - dp * cr * dr + ddy * cr * cp - dy * (sr * dr * cp + cr * sp * dp),
        ],
        axis=-1,
    )


def transform(xyz: np.ndarray, R: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transforms from translations (N, 3) or (3,) and rotations (N, 3, 3) or (3, 3)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    T = np.zeros((*R.shape[:-2], 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = xyz
    T[..., 3, 3] = 1.0
    return T


def extrinsic(xyz_m: tuple[float, float, float], rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """4x4 pose from a translation (m) and roll/pitch/yaw (deg)."""
    return transform(np.asarray(xyz_m, dtype=np.float64), rot_zyx(np.radians(rpy_deg))[0])


#: Rotation of the camera optical frame (z forward, x right, y down) in a camera body frame
#: (x forward, y left, z up): its columns are the optical axes written in body axes.
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
