"""``rugslam inspect``: what a bag holds, in readable columns.

Format, time span, every topic with its type, count, rate and sensor role, the point layout
of the first cloud of each PointCloud2 topic, the sensors the pipeline would pick, and the
static transforms.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from scipy.spatial.transform import Rotation

from rugslam.io.bag_reader import open_bag
from rugslam.io.frames import SensorTopics, find_topics, role_of
from rugslam.types import NS_PER_S, StaticTransform

DATATYPE_NAMES = {
    1: "INT8",
    2: "UINT8",
    3: "INT16",
    4: "UINT16",
    5: "INT32",
    6: "UINT32",
    7: "FLOAT32",
    8: "FLOAT64",
}


@dataclass(frozen=True)
class TopicSummary:
    name: str
    msgtype: str
    count: int
    rate_hz: float | None
    role: str | None  # lidar, imu, camera, camera_info, odometry, tf (see frames.ROLE_TYPES)


@dataclass(frozen=True)
class CloudSummary:
    """Layout of the first PointCloud2 of a topic."""

    topic: str
    fields: list[tuple[str, int, int, int]]  # name, datatype (1..8), offset (bytes), count
    height: int
    width: int
    point_step: int
    is_bigendian: bool
    is_dense: bool

    @property
    def point_count(self) -> int:
        return self.height * self.width


@dataclass
class BagSummary:
    path: Path
    bag_format: str  # ROS1, ROS2 mcap, ROS2 sqlite3
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: list[TopicSummary]
    clouds: list[CloudSummary] = field(default_factory=list)
    sensors: SensorTopics | None = None
    static_transforms: list[StaticTransform] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return (
            0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) / NS_PER_S
        )

    def format(self) -> str:
        """Multi-line, column-aligned report."""
        lines = [
            f"bag       {self.path}",
            f"format    {self.bag_format}",
            f"duration  {self.duration_s:.3f} s",
            f"start     {_when(self.start_ns)}",
            f"end       {_when(self.end_ns)}",
            f"messages  {self.message_count}",
            "",
        ]
        lines += _table(
            ["topic", "type", "count", "rate Hz", "role"],
            [[t.name, t.msgtype, str(t.count), _rate(t.rate_hz), t.role or "-"] for t in self.topics],
            right={2, 3},
        )
        for cloud in self.clouds:
            order = "big-endian" if cloud.is_bigendian else "little-endian"
            dense = "dense" if cloud.is_dense else "not dense"
            lines += [
                "",
                f"PointCloud2 {cloud.topic}: {cloud.point_count} points ({cloud.height} x {cloud.width}), "
                f"point_step {cloud.point_step} B, {order}, {dense}",
            ]
            lines += _table(
                ["field", "datatype", "offset", "count"],
                [[n, DATATYPE_NAMES.get(d, str(d)), str(o), str(c)] for n, d, o, c in cloud.fields],
                right={2, 3},
                indent="  ",
            )
        if self.sensors is not None:
            s = self.sensors
            lines += ["", "sensors (what `rugslam map` would read)"]
            for role, topic in (
                ("lidar", s.lidar),
                ("imu", s.imu),
                ("camera", s.camera),
                ("camera_info", s.camera_info),
            ):
                lines.append(f"  {role:<12}{topic or '(none)'}")
            if s.lidar is not None and s.imu is None:
                lines += [
                    "  no IMU: `rugslam map` runs lidar-only odometry (constant-velocity prediction,",
                    "  no deskewing, no gravity direction: the map's z is the first sweep's)",
                ]
        lines += ["", f"static transforms (/tf_static): {len(self.static_transforms)}"]
        if self.static_transforms:
            lines += _table(
                ["parent -> child", "x m", "y m", "z m", "roll deg", "pitch deg", "yaw deg"],
                [_transform_row(t) for t in self.static_transforms],
                right={1, 2, 3, 4, 5, 6},
                indent="  ",
            )
        return "\n".join(lines)


def inspect_bag(path: str | Path) -> BagSummary:
    """Summarise the bag at ``path`` (one pass over raw messages for the per-topic stamps)."""
    with open_bag(path) as bag:
        infos = bag.topics()
        topics = [
            TopicSummary(name, info.msgtype, info.count, info.rate_hz, role_of(info.msgtype))
            for name, info in infos.items()
        ]
        clouds = []
        for t in topics:
            if t.role == "lidar" and t.count:
                _, _, msg = next(iter(bag.messages([t.name])))
                clouds.append(
                    CloudSummary(
                        topic=t.name,
                        fields=[(f.name, int(f.datatype), int(f.offset), int(f.count)) for f in msg.fields],
                        height=int(msg.height),
                        width=int(msg.width),
                        point_step=int(msg.point_step),
                        is_bigendian=bool(msg.is_bigendian),
                        is_dense=bool(msg.is_dense),
                    )
                )
        return BagSummary(
            path=bag.path,
            bag_format=bag.format,
            start_ns=bag.start_ns,
            end_ns=bag.end_ns,
            message_count=bag.message_count,
            topics=topics,
            clouds=clouds,
            sensors=find_topics(bag),
            static_transforms=bag.static_transforms(),
        )


def _when(stamp_ns: int | None) -> str:
    if stamp_ns is None:
        return "-"
    moment = datetime.fromtimestamp(stamp_ns / NS_PER_S, tz=timezone.utc)
    return f"{moment:%Y-%m-%d %H:%M:%S}.{stamp_ns % NS_PER_S // 1_000_000:03d} UTC ({stamp_ns} ns)"


def _rate(rate_hz: float | None) -> str:
    return "-" if rate_hz is None else f"{rate_hz:.2f}"


def _transform_row(t: StaticTransform) -> list[str]:
    roll, pitch, yaw = Rotation.from_matrix(t.T[:3, :3]).as_euler("xyz", degrees=True)  # ROS fixed-axis RPY
    x, y, z = t.T[:3, 3]
    values = [x, y, z, roll, pitch, yaw]
    return [f"{t.parent} -> {t.child}"] + [f"{0.0 if abs(v) < 5e-7 else v:.4f}" for v in values]


def _table(header: list[str], rows: list[list[str]], right: set[int], indent: str = "") -> list[str]:
    """Rows of text columns padded to equal widths; columns in ``right`` are right-aligned."""
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]

    def line(row: list[str]) -> str:
        cells = [
            cell.rjust(w) if i in right else cell.ljust(w)
            for i, (cell, w) in enumerate(zip(row, widths, strict=True))
        ]
        return (indent + "  ".join(cells)).rstrip()

    return [line(header)] + [line(row) for row in rows]
