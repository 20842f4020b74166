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
        self.stopped_at_ns: int | None = None  # the last sample's stamp while the IMU is stopped
        self.last_gap_s = 0.0  # s, the longest gap bridged in the last window

    def stale(self, imu: ImuSamples, stamp_ns: int) -> bool:
        """True when ``imu`` (a frame's samples) brings nothing newer than ``stale_s`` before
        ``stamp_ns``: the IMU has stopped (or paused) while the lidar goes on."""
        newest = int(imu.stamps_ns.max()) if len(imu) else None
        if self._last is not None:
            held = int(self._last.stamps_ns[-1])
            newest = held if newest is None else max(newest, held)
        return newest is not None and (stamp_ns - newest) / NS_PER_S > self.stale_s

    def window(self, imu: ImuSamples) -> ImuSamples:
        """This frame's finite samples with the newest earlier sample in front."""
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
        return window
