"""Inputs checked before they are trusted: units and clocks that would give a wrong trajectory
without a word.

Read from the first messages of a bag, before the run (``check_inputs``):

- per-point ``time``: a sweep's time span against the period between sweeps. A span a thousand
  (or a million, a billion) times the period is milliseconds (microseconds, nanoseconds)
  written as seconds;
- acceleration: at any speed a ground robot's mean specific force is gravity, 9.81 m/s^2; a
  median of about 1 is an IMU reporting in g;
- gyro: integrating the gyro over the first second must keep gravity where the accelerometer
  sees it. A gyro in deg/s read as rad/s turns gravity 57 times too far (on the simulator the
  mean error is 25 degrees against 6 for the right units); when the same rates divided by 57
  track gravity markedly better, it is degrees per second;
- clocks: the first IMU stamp and the first sweep stamp of a recording lie within a fraction of
  a second; far apart, the IMU runs on another clock.

Unambiguous cases (the first three) raise one line naming the config switch that fixes them;
the clock check warns (a recording may start its IMU late). Each check is skipped where its
switch is already set. Agreement of the gyro with the lidar during the run is checked by the
registration's verification (rugslam.slam.verification).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rugslam.errors import RugslamError
from rugslam.io.bag_reader import BagReader
from rugslam.io.imu import imu_sample
from rugslam.io.messages import time_to_ns
from rugslam.io.pointcloud2 import sweep_from_pointcloud2
from rugslam.types import NS_PER_S

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665
#: IMU messages read for the checks (1 s at 200 Hz)
IMU_SAMPLES = 200
#: s, first IMU and first sweep stamps further apart than this suggest two clocks
MAX_CLOCK_GAP_S = 0.5


class InputUnitsError(RugslamError):
    """An input's units look wrong: the message names the switch that fixes them."""


@dataclass(frozen=True)
class InputReport:
    """What the checks measured (for the pre-check print and tests)."""

    time_span_ratio: float | None  # a sweep's point-time span / the sweep period
    accel_median_m_s2: float | None
    gyro_median_rad_s: float | None
    clock_gap_s: float | None  # first IMU stamp - first sweep stamp
    warnings: tuple[str, ...] = ()


def check_inputs(bag: BagReader, lidar_topic: str, imu_topic: str | None, io) -> InputReport:
    """Measure the first sweeps and IMU samples; raise InputUnitsError where units are wrong."""
    stamps, span = first_sweeps(bag, lidar_topic)
    ratio = None
    if span is not None and len(stamps) >= 2:
        period_s = (stamps[1] - stamps[0]) / NS_PER_S
        if period_s > 0:
            ratio = span * io.point_time_scale / period_s
            _check_time_ratio(ratio, span, period_s, io)
    accel = gyro = gap = None
    warnings: list[str] = []
    if imu_topic is not None:
        samples = first_imu(bag, imu_topic)
        if samples:
            imu_stamps = np.array([s[0] for s in samples], np.int64)
            gyro = float(np.median(np.linalg.norm([s[1] for s in samples], axis=1))) * io.imu_gyro_scale
            accel = float(np.median(np.linalg.norm([s[2] for s in samples], axis=1))) * io.imu_accel_scale
            _check_accel(accel, io)
            _check_gyro(samples, io)
            if stamps:
                gap = (int(imu_stamps[0]) - stamps[0]) / NS_PER_S + io.imu_time_offset_s
                if abs(gap) > MAX_CLOCK_GAP_S:
                    text = (
                        f"the first IMU stamp is {gap:+.3f} s from the first sweep's: if the IMU runs on "
                        f"another clock, set io.imu_time_offset_s: {-gap:.3f}"
                    )
                    log.warning(text)
                    warnings.append(text)
    return InputReport(ratio, accel, gyro, gap, tuple(warnings))


def _check_time_ratio(ratio: float, span: float, period_s: float, io) -> None:
    if ratio < 30 or not io.check_inputs:
        return
    power = int(round(math.log(ratio, 1000)))
    unit, scale = {1: ("milliseconds", 1e-3), 2: ("microseconds", 1e-6), 3: ("nanoseconds", 1e-9)}.get(
        power, ("some other unit", 1.0 / ratio)
    )
    raise InputUnitsError(
        f"per-point time spans {span:g} in a sweep {period_s:.3f} s long: it looks like {unit}; "
        f"set io.point_time_scale: {scale:g} (or io.check_inputs: false)"
    )


def _check_accel(accel: float, io) -> None:
    if not io.check_inputs or io.imu_accel_scale != 1.0:
        return
    if 0.5 <= accel <= 2.0:
        raise InputUnitsError(
            f"IMU acceleration has a median magnitude of {accel:.3f} (gravity is 9.81 m/s^2): it looks like "
            f"g; set io.imu_accel_scale: {GRAVITY_M_S2} (or io.check_inputs: false)"
        )
    if not 5.0 <= accel <= 15.0:
        log.warning("IMU acceleration has a median magnitude of %.3f m/s^2, not gravity's 9.81", accel)


def gravity_tracking_error_deg(samples: list[tuple[int, np.ndarray, np.ndarray]], gyro_scale: float) -> float:
    """deg, mean angle between gravity carried along by the gyro (x ``gyro_scale``) and gravity as
    the accelerometer sees it (a 0.1 s moving mean, so vibration averages out)."""
    t = np.array([s[0] for s in samples], np.int64) / NS_PER_S
    w = np.array([s[1] for s in samples]) * gyro_scale
    a = np.array([s[2] for s in samples])
    kernel = np.ones(21) / 21
    smooth = np.column_stack([np.convolve(a[:, i], kernel, mode="same") for i in range(3)])
    seen = smooth / np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-9)
    g = seen[0].copy()
    errors = []
    for k in range(1, len(t)):
        g = Rotation.from_rotvec(-w[k - 1] * (t[k] - t[k - 1])).apply(g)  # a body vector under rotation
        errors.append(math.degrees(math.acos(float(np.clip(g @ seen[k], -1.0, 1.0)))))
    return float(np.mean(errors)) if errors else 0.0


def _check_gyro(samples: list[tuple[int, np.ndarray, np.ndarray]], io) -> None:
    if not io.check_inputs or io.imu_gyro_scale != 1.0 or len(samples) < 50:
        return
    as_given = gravity_tracking_error_deg(samples, 1.0)
    as_degrees = gravity_tracking_error_deg(samples, math.pi / 180.0)
    if as_given > 10.0 and as_given > 2.0 * as_degrees:
        raise InputUnitsError(
            f"the gyro turns gravity {as_given:.0f} deg away from where the accelerometer sees it over the "
            f"first second ({as_degrees:.0f} deg if read as deg/s): it looks like deg/s; set "
            "io.imu_gyro_scale: 0.0174533 (or io.check_inputs: false)"
        )


def first_sweeps(bag: BagReader, topic: str, count: int = 2) -> tuple[list[int], float | None]:
    """Stamps (ns) of the first sweeps and the first timed sweep's per-point time span (as stored)."""
    stamps: list[int] = []
    span = None
    for _, _, msg in bag.messages([topic]):
        stamps.append(time_to_ns(msg.header.stamp))
        if span is None:
            sweep = sweep_from_pointcloud2(msg)
            if sweep.time is not None:
                finite = sweep.time[np.isfinite(sweep.time)]
                span = float(finite.max() - finite.min()) if len(finite) else None
        if len(stamps) >= count:
            break
    return stamps, span


def first_imu(bag: BagReader, topic: str) -> list[tuple[int, np.ndarray, np.ndarray]]:
    samples = []
    for _, _, msg in bag.messages([topic]):
        try:
            sample = imu_sample(msg)
        except RugslamError:
            break  # not an IMU message: the run's own check says so
        if np.all(np.isfinite(sample[1])) and np.all(np.isfinite(sample[2])):
            samples.append(sample)
        if len(samples) >= IMU_SAMPLES:
            break
    return samples
