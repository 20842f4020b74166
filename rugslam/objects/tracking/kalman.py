"""A bank of linear constant-velocity Kalman filters, one per track, vectorised over tracks.

State ``[m measured components, d velocities]``: the first ``d`` measured components (the
position) move with the velocities, the rest (box size, heading) are constant. The
measurement is the ``m`` components. With ``m = d = 3`` this is the fusion tracker's
position/velocity filter; with ``m = 7, d = 3`` it is AB3DMOT's 10-D box filter. One numpy
call serves every track, so a frame costs the same few operations however many tracks there are.
"""

from __future__ import annotations

import numpy as np


class KalmanBank:
    """Constant-velocity filters for many tracks: add, predict all, update some, remove."""

    def __init__(self, n_meas: int, n_vel: int, p0: np.ndarray, q: np.ndarray, r: np.ndarray) -> None:
        """``p0``, ``q``: (m + d,) initial and per-step process variances; ``r``: (m,) measurement ones."""
        self.m, self.d = n_meas, n_vel
        n = n_meas + n_vel
        self.F = np.eye(n)
        self.F[:n_vel, n_meas:] = np.eye(n_vel)  # per step; scaled by dt in predict
        self.H = np.eye(n_meas, n)
        self.P0 = np.diag(np.asarray(p0, float))
        self.Q = np.diag(np.asarray(q, float))
        self.R = np.diag(np.asarray(r, float))
        self.x = np.zeros((0, n))
        self.P = np.zeros((0, n, n))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def add(self, z: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Start filters at measurements ``z`` (k, m), velocity zero unless given (k, d)."""
        z = np.asarray(z, float).reshape(-1, self.m)
        x = np.zeros((len(z), self.m + self.d))
        x[:, : self.m] = z
        if velocity is not None:
            x[:, self.m :] = velocity
        self.x = np.vstack([self.x, x])
        self.P = np.concatenate([self.P, np.repeat(self.P0[None], len(z), 0)])

    def keep(self, mask: np.ndarray) -> None:
        self.x, self.P = self.x[mask], self.P[mask]

    def predict(self, dt: float = 1.0) -> None:
        """Advance every filter by ``dt`` (the unit the velocities are in: frames or seconds)."""
        F = self.F.copy()
        F[: self.d, self.m :] *= dt
        self.x = self.x @ F.T
        self.P = F @ self.P @ F.T + self.Q * dt

    def update(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Correct filters ``idx`` with measurements ``z`` (k, m)."""
        if len(idx) == 0:
            return
        x, P = self.x[idx], self.P[idx]
        y = np.asarray(z, float) - x[:, : self.m]
        PHt = P[:, :, : self.m]  # P H^T, since H selects the first m components
        S = PHt[:, : self.m, :] + self.R
        K = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
        self.x[idx] = x + np.einsum("kij,kj->ki", K, y)
        self.P[idx] = P - K @ PHt.transpose(0, 2, 1)

    @property
    def velocity(self) -> np.ndarray:
        return self.x[:, self.m :]
