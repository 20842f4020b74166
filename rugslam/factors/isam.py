"""iSAM2 with the odometry loop's named keys, and a fall-back for ill-conditioned systems.

Keys follow LIO-SAM and GTSAM's examples (``gtsam.symbol_shorthand``): ``X(i)`` the pose of
keyframe i (``T_map_imu``, Pose3), ``V(i)`` its velocity in the map frame (m/s, Vector3),
``B(i)`` its IMU bias (``imuBias.ConstantBias``: accelerometer m/s^2, gyroscope rad/s).

iSAM2's default Cholesky factorization squares the system's condition number, so a loose prior
(an unknown heading given a standard deviation of 1e3 rad, say) next to tight odometry makes it
throw "Indeterminate linear system". QR works on the system itself and copes. The wrapper starts
with the configured factorization; if it fails that way it rebuilds the problem once with QR
(all factors so far, from the current estimate) and stays on QR. A system that QR cannot solve
either is truly under-constrained: that becomes a GraphError naming the variable.
"""

from __future__ import annotations

import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from rugslam.errors import RugslamError

log = logging.getLogger(__name__)

__all__ = ["B", "V", "X", "GraphError", "Isam"]


class GraphError(RugslamError):
    """The factor graph cannot be solved (an under-constrained variable)."""


def _is_indeterminate(exc: RuntimeError) -> bool:
    return "Indeterminate linear system" in str(exc) or "Indeterminant linear system" in str(exc)


def _first_line_naming_the_variable(exc: RuntimeError) -> str:
    text = " ".join(str(exc).split())
    start = text.find("(Symbol:")
    symbol = text[start + 9 : text.find(")", start)] if start >= 0 else "unknown"
    return f"factor graph is under-constrained near variable {symbol} (add a prior or a measurement)"


class Isam:
    """Incremental smoothing: add factors and initial values, ``update()``, read the estimate."""

    def __init__(
        self, relinearize_threshold: float = 0.1, relinearize_skip: int = 1, factorization: str = "CHOLESKY"
    ):
        if factorization not in ("CHOLESKY", "QR"):
            raise GraphError(f"unknown factorization {factorization!r} (expected CHOLESKY or QR)")
        self._threshold = relinearize_threshold
        self._skip = relinearize_skip
        self.factorization = factorization
        self._isam = self._make(factorization)
        self._all = gtsam.NonlinearFactorGraph()  # every factor so far, to rebuild with QR
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._estimate = gtsam.Values()

    def _make(self, factorization: str) -> gtsam.ISAM2:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._threshold)
        params.relinearizeSkip = self._skip
        params.setFactorization(factorization)
        return gtsam.ISAM2(params)

    def add(self, factor: gtsam.NonlinearFactor) -> None:
        """Queue a factor for the next update."""
        self._new_factors.add(factor)

    def insert(self, key: int, value) -> None:
        """Queue an initial value of a new variable (Pose3, numpy 3-vector, ConstantBias)."""
        if isinstance(value, np.ndarray):
            self._new_values.insert(key, np.asarray(value, dtype=np.float64))
        else:
            self._new_values.insert(key, value)

    def update(self, extra_iterations: int = 0) -> None:
        """Add what was queued and solve; ``extra_iterations`` more iSAM2 steps refine it."""
        factors, values = self._new_factors, self._new_values
        self._new_factors, self._new_values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        try:
            self._isam.update(factors, values)
        except RuntimeError as exc:
            if not _is_indeterminate(exc):
                raise
            if self.factorization == "QR":
                raise GraphError(_first_line_naming_the_variable(exc)) from exc
            self._rebuild_with_qr(factors, values)
        self._all.push_back(factors)
        for _ in range(extra_iterations):
            self._isam.update()
        self._estimate = self._isam.calculateEstimate()

    def _rebuild_with_qr(self, factors: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        log.warning("iSAM2: Cholesky found the system indeterminate; switching to QR factorization")
        self.factorization = "QR"
        self._isam = self._make("QR")
        graph = gtsam.NonlinearFactorGraph()
        graph.push_back(self._all)
        graph.push_back(factors)
        start = gtsam.Values(self._estimate)
        start.insert(values)
        try:
            self._isam.update(graph, start)
        except RuntimeError as exc:
            if not _is_indeterminate(exc):
                raise
            raise GraphError(_first_line_naming_the_variable(exc)) from exc

    @property
    def estimate(self) -> gtsam.Values:
        """The latest estimate of every variable."""
        return self._estimate

    def pose(self, i: int) -> np.ndarray:
        """4x4 ``T_map_imu`` of keyframe i."""
        return self._estimate.atPose3(X(i)).matrix()

    def velocity(self, i: int) -> np.ndarray:
        """(3,) m/s, map frame."""
        return np.asarray(self._estimate.atVector(V(i)))

    def bias(self, i: int) -> gtsam.imuBias.ConstantBias:
        return self._estimate.atConstantBias(B(i))

    def marginal_covariance(self, key: int) -> np.ndarray:
        """Covariance of one variable in its tangent space (Pose3: rotation rad, then m)."""
        return np.asarray(self._isam.marginalCovariance(key))

    @property
    def num_factors(self) -> int:
        return int(self._all.size())
