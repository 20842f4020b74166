"""IMU samples for propagation, bridged across frames and gaps.

Frames carry the IMU samples of their own window (rugslam.io.frames: sorted, repeated stamps
dropped). Propagation needs a reading at every instant, including before a frame's first sample
and across a dropout: the bridge puts the newest sample it has seen in front of each window
(a zero-order hold), so a gap, or a frame with no samples at all, is crossed by holding the last
reading. Non-finite samples are dropped first. Holding is only right for a short gap: once no
sample has come for ``stale_s`` the IMU counts as stopped, and the bridge gives no samples at
all until it returns, so the odometry predicts without it instead of from a frozen reading.
"""

from __future__ import annotations

import logging

import numpy as np

from rugslam.types import NS_PER_S, ImuSamples

log = logging.getLogger(__name__)


class ImuBridge:
    """Holds the newest IMU sample between frames; ``max_gap_s`` (s) longer gaps are reported."""

    def __init__(self, max_gap_s: float, stale_s: float = 0.5):
        self.max_gap_s = max_gap_s
        self.stale_s = stale_s
        self._last: ImuSamples | None = None
        self.stopped = False  # no sample for stale_s while the lidar goes on
        self.last_gap_s = 0.0  # s, the longest gap bridged in the last window

    def window(self, imu: ImuSamples, stamp_ns: int) -> ImuSamples:
        """This frame's finite samples with the newest earlier sample in front; none while the
        IMU has stopped (its newest sample more than ``stale_s`` before the sweep at
        ``stamp_ns``), said once when it stops and once when it is back."""
        ok = np.all(np.isfinite(imu.angular_velocity), axis=1) & np.all(
            np.isfinite(imu.linear_acceleration), axis=1
        )
        parts = [imu.stamps_ns[ok]], [imu.angular_velocity[ok]], [imu.linear_acceleration[ok]]
        if self._last is not None:
            held = (self._last.stamps_ns, self._last.angular_velocity, self._last.linear_acceleration)
            for part, value in zip(parts, held, strict=True):
                part.insert(0, value)
        stamps, gyro, acc = (np.concatenate(p) for p in parts)
        # consecutive windows overlap by design: the held sample may repeat one of this window's
        stamps, first = np.unique(stamps, return_index=True)
        window = ImuSamples(stamps.astype(np.int64), gyro[first], acc[first], imu.frame_id)
        self.last_gap_s = 0.0
        if len(window):
            gaps = np.diff(window.stamps_ns) / NS_PER_S
            self.last_gap_s = float(gaps.max()) if len(gaps) else 0.0
            if len(gaps) and gaps.max() > self.max_gap_s:
                log.warning("IMU gap of %.3f s: holding the last reading across it", gaps.max())
            self._last = ImuSamples(
                window.stamps_ns[-1:], window.angular_velocity[-1:], window.linear_acceleration[-1:]
            )
        silent_s = (stamp_ns - int(self._last.stamps_ns[-1])) / NS_PER_S if self._last is not None else 0.0
        stopped = silent_s > self.stale_s
        if stopped != self.stopped:
            self.stopped = stopped
            if stopped:
                log.warning(
                    "the IMU has stopped (no sample for %.1f s at %d ns): predicting with constant "
                    "velocity and not deskewing until it returns", self.stale_s, stamp_ns,
                )  # fmt: skip
            else:
                log.warning("the IMU is back at %d ns: predicting with it again", stamp_ns)
        return ImuSamples.empty(imu.frame_id) if stopped else window
