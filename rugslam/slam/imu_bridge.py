"""IMU samples for propagation, bridged across frames and gaps.

Frames carry the IMU samples of their own window (rugslam.io.frames: sorted, repeated stamps
dropped). Propagation needs a reading at every instant, including before a frame's first sample
and across a dropout: the bridge puts the newest sample it has seen in front of each window
(a zero-order hold), so a gap, or a frame with no samples at all, is crossed by holding the last
reading. Non-finite samples are dropped first.
"""

from __future__ import annotations

import logging

import numpy as np

from rugslam.types import NS_PER_S, ImuSamples

log = logging.getLogger(__name__)


class ImuBridge:
    """Holds the newest IMU sample between frames; ``max_gap_s`` (s) longer gaps are reported."""

    def __init__(self, max_gap_s: float):
        self.max_gap_s = max_gap_s
        self._last: ImuSamples | None = None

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
        if len(window):
            gaps = np.diff(window.stamps_ns) / NS_PER_S
            if len(gaps) and gaps.max() > self.max_gap_s:
                log.warning("IMU gap of %.3f s: holding the last reading across it", gaps.max())
            self._last = ImuSamples(
                window.stamps_ns[-1:], window.angular_velocity[-1:], window.linear_acceleration[-1:]
            )
        return window
