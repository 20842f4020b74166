"""The part of a sweep's odometry work that needs the sweep alone, done ahead of it.

Which points are usable (finite, within the range limits, timed), their times, and which of
them are registered (one per ``source_voxel_m`` voxel, the first in bag order) depend on the
sweep and the config only, not on the odometry's state. ``rugslam map`` decodes the next sweeps
in a second thread (:mod:`rugslam.io.prefetch`); :meth:`rugslam.slam.odometry.Odometry.prepare`
lets that thread do this part too, so the main thread, which bounds the sweeps per second on
two cores, starts from the prepared arrays. numpy releases the GIL in the sort and the
element-wise passes this is made of, so the two threads do run side by side.

The odometry uses a preparation only for the sweep it was made from (the same object and the
same arrays), so a frame changed after it was prepared (a fault injected, a test's edit) is
prepared again in the main thread; the result is the same either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.geometry import one_per_voxel
from rugslam.types import Frame, Sweep


@dataclass(frozen=True)
class PreparedSweep:
    """A sweep's usable points, their times and the registered subset (see the module doc)."""

    sweep: Sweep  # what it was made from
    xyz_ref: np.ndarray  # sweep.xyz as it was (identity, to tell a changed sweep)
    time_ref: np.ndarray | None  # sweep.time as it was
    valid: np.ndarray  # (N,) bool over the input points
    xyz: np.ndarray  # (V, 3) float64, m, the valid points, lidar frame (not deskewed)
    times_s: np.ndarray  # (V,) s after the sweep start, of the valid points
    source_keep: np.ndarray  # (V,) bool, the first valid point of each source voxel

    def fits(self, sweep: Sweep) -> bool:
        """Whether this preparation was made from ``sweep`` as it is now."""
        return self.sweep is sweep and self.xyz_ref is sweep.xyz and self.time_ref is sweep.time


@dataclass
class PreparedFrame(Frame):
    """A frame that carries its sweep's preparation (None: the odometry does it itself)."""

    prepared: PreparedSweep | None = None


def valid_points(sweep: Sweep, min_range_m: float, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool: the points within [min_range_m, max_range_m] of the sensor (NaN points fail
    the test), and, for a sweep with a time field, finite times; and those points' times (s
    after the start; None for a sweep without a time field, which the odometry times itself)."""
    xyz = np.asarray(sweep.xyz, dtype=np.float64)
    r2 = np.einsum("ij,ij->i", xyz, xyz)  # NaN for a NaN point, so the range test drops it
    ok = (r2 >= min_range_m**2) & (r2 <= max_range_m**2)
    if sweep.time is None:
        return ok, None
    times = np.asarray(sweep.time, dtype=np.float64)
    ok &= np.isfinite(times)
    return ok, times[ok]


def prepare_sweep(
    sweep: Sweep, min_range_m: float, max_range_m: float, source_voxel_m: float
) -> PreparedSweep | None:
    """The preparation of a timed sweep; None for one without a time field (its times depend
    on how the odometry decided to time such sweeps, state the main thread holds)."""
    if sweep.time is None:
        return None
    valid, times = valid_points(sweep, min_range_m, max_range_m)
    xyz = np.asarray(sweep.xyz, dtype=np.float64)[valid]
    return PreparedSweep(sweep, sweep.xyz, sweep.time, valid, xyz, times, one_per_voxel(xyz, source_voxel_m))
