"""Model-free predictors: constant velocity, a constant-velocity Kalman filter, least squares.

All take (N, P, D) histories sampled every ``dt_s`` seconds (metres) and return (N, F, D)
futures in the same frame. They are batched: every history in a call has the same length,
so one covariance recursion serves the whole batch.
"""

from __future__ import annotations

import numpy as np

# Prior spread of the initial velocity, m/s: wide enough that the first measured step decides it.
_INITIAL_VELOCITY_STD_MPS = 10.0


def constant_velocity(past: np.ndarray, future_steps: int) -> np.ndarray:
    """Repeat the last observed step; a single-point history stands still."""
    step = past[:, -1] - past[:, -2] if past.shape[1] > 1 else np.zeros_like(past[:, -1])
    k = np.arange(1, future_steps + 1, dtype=np.float64)[None, :, None]
    return past[:, -1:, :] + k * step[:, None, :]


def kalman_gains(steps: int, dt_s: float, accel_std_mps2: float, meas_std_m: float) -> np.ndarray:
    """(steps, 2) Kalman gains of a 1D constant-velocity filter updated at every step.

    The state is (position m, velocity m/s), driven by white acceleration noise; the gains
    do not depend on the measurements, so they are computed once per history length.
    """
    F = np.array([[1.0, dt_s], [0.0, 1.0]])
    q = accel_std_mps2**2
    Q = q * np.array([[dt_s**4 / 4, dt_s**3 / 2], [dt_s**3 / 2, dt_s**2]])
    r = meas_std_m**2
    P = np.diag([r, _INITIAL_VELOCITY_STD_MPS**2])
    gains = np.zeros((steps, 2))
    for k in range(steps):
        P = F @ P @ F.T + Q
        gain = P[:, 0] / (P[0, 0] + r)
        P = P - np.outer(gain, P[0, :])
        gains[k] = gain
    return gains


def kalman_filter(
    past: np.ndarray, future_steps: int, dt_s: float, accel_std_mps2: float, meas_std_m: float
) -> np.ndarray:
    """Filter the history with a constant-velocity Kalman filter (each axis), then roll it out."""
    position = past[:, 0].copy()
    velocity = np.zeros_like(position)
    for gain, z in zip(
        kalman_gains(past.shape[1] - 1, dt_s, accel_std_mps2, meas_std_m),
        np.moveaxis(past[:, 1:], 1, 0),
        strict=True,
    ):
        position = position + dt_s * velocity
        innovation = z - position
        position = position + gain[0] * innovation
        velocity = velocity + gain[1] * innovation
    t = dt_s * np.arange(1, future_steps + 1, dtype=np.float64)[None, :, None]
    return position[:, None, :] + t * velocity[:, None, :]


def least_squares(past: np.ndarray, future_steps: int, degree: int = 2) -> np.ndarray:
    """Fit a polynomial in time to each axis of the history and extrapolate it.

    The degree drops to what the history supports (P points fit a degree P-1 polynomial).
    """
    p = past.shape[1]
    degree = min(degree, p - 1)
    t_past = np.arange(-(p - 1), 1, dtype=np.float64)
    t_future = np.arange(1, future_steps + 1, dtype=np.float64)
    # One pseudo-inverse fits every track and axis at once.
    fit = np.linalg.pinv(np.vander(t_past, degree + 1))  # (degree+1, P)
    coeffs = np.einsum("cp,npd->ncd", fit, past)
    return np.einsum("fc,ncd->nfd", np.vander(t_future, degree + 1), coeffs)
