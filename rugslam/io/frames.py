"""Assemble time-ordered sensor frames from a bag: one per lidar sweep.

A frame is the sweep, the IMU samples the odometry needs for it, and the camera image
nearest to it. Frames are built while streaming the bag (memory holds a few sweeps, not the
recording). All times are header stamps; the bag's log times only decide when enough has
been read to close a frame.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from rugslam.errors import BagError
from rugslam.io.bag_reader import BagReader
from rugslam.io.images import compressed_image_from_msg, image_from_msg
from rugslam.io.imu import imu_sample
from rugslam.io.messages import time_to_ns
from rugslam.io.pointcloud2 import sweep_from_pointcloud2
from rugslam.types import NS_PER_S, Frame, Image, ImuSamples, Sweep

log = logging.getLogger(__name__)

#: Message types that play each sensor role.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "lidar": ("sensor_msgs/msg/PointCloud2",),
    "imu": ("sensor_msgs/msg/Imu",),
    "camera": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "odometry": ("nav_msgs/msg/Odometry",),
    "tf": ("tf2_msgs/msg/TFMessage",),
}
#: s, largest |per-point time| taken as real: no sweep lasts this long, so larger values (a
#: corrupt 3e38) are damage, and would put the sweep's end beyond any int64 stamp.
MAX_POINT_TIME_S = 10.0
#: Largest IMU readings taken as real (rad/s, m/s^2): MEMS parts saturate near 35 rad/s and
#: 16-200 g. Beyond these (or not finite) a sample is damage and would turn the motion into NaN.
MAX_GYRO_RAD_S = 200.0
MAX_ACCEL_M_S2 = 2000.0
#: How messages name each role ("not an IMU message").
_ROLE_NAMES = {"lidar": "a lidar", "imu": "an IMU", "camera": "a camera", "camera_info": "a camera_info"}
#: Name fragments that make a topic the better pick when several share a role (earlier wins).
_PREFERRED_NAMES: dict[str, tuple[str, ...]] = {
    "lidar": ("points_raw", "velodyne_points", "points", "lidar", "cloud"),
    "imu": ("imu/data", "imu"),
    "camera": ("image_raw", "image_color", "image_rect", "image"),
}


def role_of(msgtype: str) -> str | None:
    """The sensor role ("lidar", "imu", "camera", "camera_info", "odometry", "tf") of a message type."""
    return next((role for role, types in ROLE_TYPES.items() if msgtype in types), None)


@dataclass(frozen=True)
class SensorTopics:
    """The topics the pipeline reads; None where the bag has no such sensor."""

    lidar: str | None
    imu: str | None
    camera: str | None = None
    camera_info: str | None = None


def find_topics(
    reader: BagReader,
    lidar: str | None = None,
    imu: str | None = None,
    camera: str | None = None,
    camera_info: str | None = None,
) -> SensorTopics:
    """Pick the lidar, IMU, camera and camera_info topics, by message type.

    A name given here is checked (it must exist and carry the role's type); a role left None
    is found by type, and when several topics qualify, by name (e.g. ``points_raw`` before
    ``points_filtered``), then by message count. The camera_info topic defaults to the one
    beside the image topic (same namespace).
    """
    topics = reader.topics(stamps=False)

    def check(role: str, name: str) -> str:
        reader.require(name)
        if topics[name].msgtype not in ROLE_TYPES[role]:
            raise BagError(f"topic {name!r} carries {topics[name].msgtype}, not {_ROLE_NAMES[role]} message")
        return name

    def pick(role: str, near: str | None = None) -> str | None:
        candidates = [name for name, info in topics.items() if info.msgtype in ROLE_TYPES[role]]
        if not candidates:
            return None
        fragments = _PREFERRED_NAMES.get(role, ())

        def rank(name: str) -> tuple[int, int, int, str]:
            hits = [i for i, fragment in enumerate(fragments) if fragment in name]
            shared = len(_common_prefix(name, near)) if near else 0
            return (-shared, min(hits, default=len(fragments)), -topics[name].count, name)

        return min(candidates, key=rank)

    lidar = check("lidar", lidar) if lidar else pick("lidar")
    imu = check("imu", imu) if imu else pick("imu")
    camera = check("camera", camera) if camera else pick("camera")
    camera_info = check("camera_info", camera_info) if camera_info else pick("camera_info", near=camera)
    return SensorTopics(lidar, imu, camera, camera_info)


def _common_prefix(a: str, b: str | None) -> str:
    b = b or ""
    n = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))
    return a[:n]


# ---------------------------------------------------------------------------------------
# frames


@dataclass(frozen=True)
class SensorUnits:
    """Corrections for sensors that do not follow REP-103 units or share the lidar's clock:
    per-point ``time`` x ``point_time_scale`` = s; gyro x ``gyro_scale`` = rad/s; acceleration x
    ``accel_scale`` = m/s^2; IMU stamp + ``imu_time_offset_ns`` = the lidar's clock."""

    point_time_scale: float = 1.0
    gyro_scale: float = 1.0
    accel_scale: float = 1.0
    imu_time_offset_ns: int = 0

    @property
    def identity(self) -> bool:
        return self == SensorUnits()


def iter_frames(
    reader: BagReader,
    lidar_topic: str,
    imu_topic: str | None,
    camera_topic: str | None = None,
    max_image_offset_s: float = 0.05,
    max_latency_s: float = 0.2,
    units: SensorUnits | None = None,
) -> Iterator[Frame]:
    """Yield one :class:`Frame` per sweep on ``lidar_topic``, in order of sweep stamp.

    With ``s_k`` the stamp (start) of sweep ``k`` and ``e_k = s_k + max(point time)`` its end
    (``e_k = s_k`` when the cloud has no time field), frame ``k`` carries the IMU samples
    with header stamps in the closed interval ``[s_{k-1}, e_k]`` (``[s_0, e_0]`` for the first
    sweep): enough to propagate from the previous sweep and to deskew this one. Windows of
    consecutive frames overlap by design. Samples are sorted by stamp; duplicated stamps are
    dropped (a warning is logged once for each problem). The image is the one whose stamp is
    nearest ``s_k``, if within ``max_image_offset_s`` seconds, else None (None too, with one
    warning, where that image does not decode).

    The bag is streamed. A frame is closed once the bag's log time passes
    ``max(e_k, s_k + max_image_offset_s) + max_latency_s``: messages that arrive (log time)
    more than ``max_latency_s`` after their header stamp, or that much out of order, are
    missed. ``units`` corrects sensors in other units or clocks before anything else.
    """
    topics = [t for t in (lidar_topic, imu_topic, camera_topic) if t]
    for topic in topics:
        reader.require(topic)
    state = _FrameAssembler(
        int(round(max_image_offset_s * NS_PER_S)), int(round(max_latency_s * NS_PER_S)), reader.path.name
    )
    state.units = units or SensorUnits()
    for topic, log_ns, msg in reader.messages(topics):
        if topic == lidar_topic:
            state.add_sweep(_sweep(msg, topic))
        elif topic == imu_topic:
            state.add_imu(msg)
        else:
            state.add_image(msg)
        yield from state.ready(log_ns)
    yield from state.ready(None)


def _sweep(msg: Any, topic: str) -> Sweep:
    if msg.__msgtype__ != "sensor_msgs/msg/PointCloud2":
        raise BagError(
            f"lidar topic {topic!r} carries {msg.__msgtype__}, expected sensor_msgs/msg/PointCloud2"
        )
    return sweep_from_pointcloud2(msg)


class _FrameAssembler:
    """Buffers sweeps, IMU samples and images until each sweep's frame can be closed."""

    def __init__(self, max_image_offset_ns: int, max_latency_ns: int, source: str) -> None:
        self.max_image_offset_ns = max_image_offset_ns
        self.max_latency_ns = max_latency_ns
        self.source = source
        self.sweeps: deque[tuple[Sweep, int]] = deque()  # with each sweep's end stamp (ns)
        self.imu: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.imu_frame = "imu"
        self.images: list[tuple[int, Any]] = []
        self.previous_start: int | None = None  # s_{k-1} of the next frame to close
        self.last_imu_ns = -1
        self.warned: set[str] = set()
        self.units = SensorUnits()

    def add_sweep(self, sweep: Sweep) -> None:
        if sweep.time is not None and self.units.point_time_scale != 1.0:
            scaled = (sweep.time * self.units.point_time_scale).astype(np.float32)
            sweep = dataclasses.replace(sweep, time=scaled)
        sweep = self._checked_times(sweep)
        if self.sweeps and sweep.stamp_ns <= self.sweeps[-1][0].stamp_ns:
            self._warn_once("sweeps", f"{self.source}: lidar sweeps out of order or repeated; dropped one")
            return
        # the end once, here: ready() asks for it at every message while the sweep waits
        self.sweeps.append((sweep, _sweep_end(sweep)))

    def _checked_times(self, sweep: Sweep) -> Sweep:
        """``sweep`` with its per-point times usable: NaN / inf / absurd times (damage) become 0 s.

        A point time that is not finite (or beyond MAX_POINT_TIME_S) cannot place the point
        within the sweep, and would end the whole run when the sweep's end is computed. The
        points stay, in bag order (per-point outputs such as labels follow that order), placed
        at the sweep start; a sweep with no usable time at all becomes untimed.
        """
        if sweep.time is None or len(sweep.time) == 0:
            return sweep
        finite = _usable_times(sweep.time)
        if finite.all():
            return sweep
        self._warn_once(
            "nan_times",
            f"{self.source}: per-point times that are NaN, infinite or beyond {MAX_POINT_TIME_S:g} s "
            "in a lidar sweep; treating them as 0 s",
        )
        time = None if not finite.any() else np.where(finite, sweep.time, 0).astype(sweep.time.dtype)
        return dataclasses.replace(sweep, time=time)

    def add_imu(self, msg: Any) -> None:
        sample = imu_sample(msg)
        if not self.units.identity:
            u = self.units
            sample = (sample[0] + u.imu_time_offset_ns, sample[1] * u.gyro_scale, sample[2] * u.accel_scale)
        self.imu_frame = msg.header.frame_id
        _, gyro, accel = sample
        if not (np.all(np.abs(gyro) <= MAX_GYRO_RAD_S) and np.all(np.abs(accel) <= MAX_ACCEL_M_S2)):
            self._warn_once(
                "imu_values",
                f"{self.source}: IMU readings that are NaN, infinite or beyond "
                f"{MAX_GYRO_RAD_S:g} rad/s / {MAX_ACCEL_M_S2:g} m/s^2; dropping those samples",
            )
            return
        if sample[0] < self.last_imu_ns:
            self._warn_once("order", f"{self.source}: IMU stamps out of order; sorting them")
        self.last_imu_ns = max(self.last_imu_ns, sample[0])
        self.imu.append(sample)

    def add_image(self, msg: Any) -> None:
        self.images.append((time_to_ns(msg.header.stamp), msg))

    def ready(self, log_ns: int | None) -> Iterator[Frame]:
        """Close every buffered sweep whose window has passed (all of them when ``log_ns`` is None)."""
        if log_ns is not None and self.previous_start is None and not self.sweeps:
            # Before the first sweep: its window opens at its own stamp, >= log_ns - latency.
            oldest = log_ns - self.max_latency_ns
            self.imu = [s for s in self.imu if s[0] >= oldest]
            self.images = [(t, m) for t, m in self.images if t >= oldest - self.max_image_offset_ns]
        while self.sweeps:
            sweep, end = self.sweeps[0]
            closes_at = max(end, sweep.stamp_ns + self.max_image_offset_ns) + self.max_latency_ns
            if log_ns is not None and log_ns <= closes_at:
                return
            self.sweeps.popleft()
            yield self._frame(sweep, end)

    def _frame(self, sweep: Sweep, end: int) -> Frame:
        start = sweep.stamp_ns if self.previous_start is None else self.previous_start
        self.imu.sort(key=lambda s: s[0])
        imu = self._imu_window(start, end)
        image = self._nearest_image(sweep.stamp_ns)
        # The next frame's window opens at this sweep's start: older samples and images are done.
        self.previous_start = sweep.stamp_ns
        self.imu = [s for s in self.imu if s[0] >= sweep.stamp_ns]
        next_stamp = self.sweeps[0][0].stamp_ns if self.sweeps else sweep.stamp_ns
        self.images = [(t, m) for t, m in self.images if t >= next_stamp - self.max_image_offset_ns]
        return Frame(sweep=sweep, imu=imu, image=image)

    def _imu_window(self, start: int, end: int) -> ImuSamples:
        window = [s for s in self.imu if start <= s[0] <= end]
        kept = [s for i, s in enumerate(window) if i == 0 or s[0] != window[i - 1][0]]
        if len(kept) < len(window):
            self._warn_once("duplicates", f"{self.source}: repeated IMU stamps; keeping the first of each")
        if not kept:
            return ImuSamples.empty(self.imu_frame)
        stamps, gyro, accel = zip(*kept, strict=True)
        return ImuSamples(np.array(stamps, np.int64), np.array(gyro), np.array(accel), self.imu_frame)

    def _nearest_image(self, stamp_ns: int) -> Image | None:
        if not self.images:
            return None
        offsets = [abs(t - stamp_ns) for t, _ in self.images]
        best = int(np.argmin(offsets))
        if offsets[best] > self.max_image_offset_ns:
            return None
        stamp, msg = self.images[best]
        try:
            if msg.__msgtype__ == "sensor_msgs/msg/CompressedImage":
                return compressed_image_from_msg(msg)
            return image_from_msg(msg)
        except BagError as exc:
            # one broken image must not end a run: its sweep becomes a lidar-only frame
            text = f"{self.source}: image at {stamp} ns does not decode ({exc}); such sweeps have no image"
            self._warn_once("image", text)
            return None

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            log.warning(text)


def _usable_times(time: np.ndarray) -> np.ndarray:
    """Mask of per-point times that are finite and within MAX_POINT_TIME_S."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(time) & (np.abs(time) <= MAX_POINT_TIME_S)


def _sweep_end(sweep: Sweep) -> int:
    """Stamp (ns) of the sweep's last point: start + largest per-point time."""
    if sweep.time is None or len(sweep.time) == 0:
        return sweep.stamp_ns
    finite = sweep.time[_usable_times(sweep.time)]  # the assembler clears them; a direct caller may not
    if len(finite) == 0:
        return sweep.stamp_ns
    return sweep.stamp_ns + int(round(float(np.max(finite)) * NS_PER_S))
