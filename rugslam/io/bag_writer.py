"""Write rugslam records into ROS bags that ROS tools open.

Formats: a ROS 2 bag folder with MCAP storage (default), the same with SQLite storage, or
a ROS 1 ``.bag`` file. Only standard message types are written (sensor_msgs, nav_msgs,
tf2_msgs), each connection carrying its message definition. The bag's log time of every
message is its header stamp, so a reader that orders by log time sees sensor time.

The bag is written into a temporary sibling and renamed onto ``path`` when the ``with``
block ends without an error: an interrupted writer never leaves a half bag under the final
name.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores

from rugslam.errors import BagError
from rugslam.io.camera_info import camera_info_to_msg
from rugslam.io.files import atomic_path
from rugslam.io.images import image_to_msg
from rugslam.io.imu import imu_to_msgs
from rugslam.io.messages import convert, header, msg_class, time_to_ns, typestore
from rugslam.io.pointcloud2 import sweep_to_pointcloud2
from rugslam.io.tf import tf_message, transform_msg
from rugslam.types import CameraInfo, Image, ImuSamples, StaticTransform, Sweep

FORMATS = ("mcap", "sqlite3", "ros1")

_FOREVER = QosTime(9223372036, 854775807)  # rclcpp's "infinite" duration
#: /tf_static is latched: late subscribers (and `ros2 bag play`) still get the transforms.
LATCHED_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _FOREVER,
    _FOREVER,
    QosLiveliness.AUTOMATIC,
    _FOREVER,
    False,
)


class BagWriter:
    """Context manager that writes one bag: ``with BagWriter(path) as bag: bag.write_sweep(...)``.

    ``fmt`` is "mcap" (ROS 2 folder, MCAP storage), "sqlite3" (ROS 2 folder, .db3 storage) or
    "ros1" (a single file; ``path`` must end in .bag so readers recognise it). Connections
    are created the first time a topic is written. ``path`` is replaced if it exists.
    """

    def __init__(self, path: str | Path, fmt: str = "mcap") -> None:
        if fmt not in FORMATS:
            raise BagError(f"unknown bag format {fmt!r} (expected one of {', '.join(FORMATS)})")
        self.path = Path(path)
        if fmt == "ros1" and self.path.suffix != ".bag":
            raise BagError(f"a ROS1 bag must be named *.bag, got {self.path.name!r}")
        self.fmt = fmt
        self._store = Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE
        self._stack: contextlib.ExitStack | None = None
        self._writer: Writer1 | Writer2 | None = None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    # -- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> BagWriter:
        stack = contextlib.ExitStack()
        tmp = stack.enter_context(atomic_path(self.path))
        if self.fmt == "ros1":
            writer: Writer1 | Writer2 = Writer1(tmp)
        else:
            plugin = StoragePlugin.MCAP if self.fmt == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(tmp, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
        try:
            writer.open()
        except BaseException:
            stack.close()
            raise
        self._stack, self._writer = stack, writer
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        writer, stack = self._require_open(), self._stack
        self._writer = self._stack = None
        assert stack is not None
        if exc_type is None:
            try:
                writer.close()
            except BaseException as close_error:
                with contextlib.suppress(Exception):
                    writer.abort()
                stack.__exit__(type(close_error), close_error, close_error.__traceback__)
                raise
            stack.close()  # renames the finished bag onto self.path
        else:
            with contextlib.suppress(Exception):
                writer.abort()
            stack.__exit__(exc_type, exc, tb)  # removes the temporary, leaves self.path alone

    def _require_open(self) -> Writer1 | Writer2:
        if self._writer is None:
            raise BagError("BagWriter is not open: use it as `with BagWriter(path) as bag:`")
        return self._writer

    # -- generic -----------------------------------------------------------------------

    def write(self, topic: str, msg: Any, stamp_ns: int) -> None:
        """Write any message (built with :mod:`rugslam.io.messages`) on ``topic`` at log time ``stamp_ns``."""
        writer = self._require_open()
        msgtype = msg.__msgtype__
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._add_connection(writer, topic, msgtype)
        elif connection.msgtype != msgtype:
            raise BagError(f"topic {topic!r} already carries {connection.msgtype}, cannot add {msgtype}")
        store = typestore(self._store)
        if self.fmt == "ros1":
            data = store.serialize_ros1(convert(msg, self._store), msgtype)
        else:
            data = store.serialize_cdr(msg, msgtype)
        writer.write(connection, int(stamp_ns), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _add_connection(self, writer: Writer1 | Writer2, topic: str, msgtype: str) -> Any:
        latched = topic == "/tf_static"
        store = typestore(self._store)
        if isinstance(writer, Writer1):
            connection = writer.add_connection(topic, msgtype, typestore=store, latching=int(latched))
        else:
            qos = [LATCHED_QOS] if latched else []
            connection = writer.add_connection(topic, msgtype, typestore=store, offered_qos_profiles=qos)
        self._connections[topic] = connection
        return connection

    # -- rugslam records ---------------------------------------------------------------

    def write_pointcloud2(self, topic: str, msg: Any, stamp_ns: int | None = None) -> None:
        """Write a PointCloud2 message; the log time defaults to its header stamp."""
        self.write(topic, msg, time_to_ns(msg.header.stamp) if stamp_ns is None else stamp_ns)

    def write_sweep(self, topic: str, sweep: Sweep) -> None:
        """Write a sweep as PointCloud2 (x y z intensity ring time) stamped at the sweep start."""
        self.write(topic, sweep_to_pointcloud2(sweep), sweep.stamp_ns)

    def write_imu(self, topic: str, imu: ImuSamples) -> None:
        """Write one sensor_msgs/Imu per sample (no orientation: covariance[0] = -1)."""
        for stamp, msg in zip(imu.stamps_ns, imu_to_msgs(imu), strict=True):
            self.write(topic, msg, int(stamp))

    def write_image(self, topic: str, image: Image) -> None:
        """Write a sensor_msgs/Image."""
        self.write(topic, image_to_msg(image), image.stamp_ns)

    def write_camera_info(self, topic: str, stamp_ns: int, info: CameraInfo) -> None:
        """Write a sensor_msgs/CameraInfo (R = I, P = [K | 0])."""
        self.write(topic, camera_info_to_msg(info, stamp_ns), stamp_ns)

    def write_tf_static(self, transforms: list[StaticTransform], stamp_ns: int) -> None:
        """Write all static transforms as one latched TFMessage on /tf_static."""
        self.write("/tf_static", tf_message(transforms, stamp_ns), stamp_ns)

    def write_odometry(
        self,
        topic: str,
        stamp_ns: int,
        T_parent_child: np.ndarray,
        parent: str,
        child: str,
        linear_velocity: np.ndarray | None = None,
        angular_velocity: np.ndarray | None = None,
    ) -> None:
        """Write a nav_msgs/Odometry: the pose of ``child`` in ``parent``.

        Velocities (m/s, rad/s) are in the child frame, as nav_msgs/Odometry specifies;
        missing ones are written as zero. Covariances are zero ("unknown").
        """
        transform = transform_msg(T_parent_child)
        t = transform.translation
        Vector3 = msg_class("geometry_msgs/msg/Vector3")

        def vector(v: np.ndarray | None) -> Any:
            x, y, z = (0.0, 0.0, 0.0) if v is None else (float(c) for c in np.asarray(v).reshape(3))
            return Vector3(x=x, y=y, z=z)

        pose = msg_class("geometry_msgs/msg/Pose")(
            position=msg_class("geometry_msgs/msg/Point")(x=t.x, y=t.y, z=t.z), orientation=transform.rotation
        )
        twist = msg_class("geometry_msgs/msg/Twist")(
            linear=vector(linear_velocity), angular=vector(angular_velocity)
        )
        msg = msg_class("nav_msgs/msg/Odometry")(
            header=header(stamp_ns, parent),
            child_frame_id=child,
            pose=msg_class("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36)),
            twist=msg_class("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=np.zeros(36)),
        )
        self.write(topic, msg, stamp_ns)
