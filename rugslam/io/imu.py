"""sensor_msgs/Imu <-> :class:`rugslam.types.ImuSamples`."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from rugslam.io.messages import header, msg_class, time_to_ns
from rugslam.types import ImuSamples


def imu_sample(msg: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """(header stamp ns, angular velocity rad/s (3,), linear acceleration m/s^2 (3,)) of one Imu."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return time_to_ns(msg.header.stamp), np.array([w.x, w.y, w.z]), np.array([a.x, a.y, a.z])


def imu_from_msgs(msgs: Iterable[Any], frame_id: str | None = None) -> ImuSamples:
    """Stack Imu messages, in the order given, into ImuSamples (frame from the first message)."""
    msgs = list(msgs)
    if not msgs:
        return ImuSamples.empty(frame_id or "imu")
    stamps, gyro, accel = zip(*(imu_sample(m) for m in msgs), strict=True)
    return ImuSamples(
        stamps_ns=np.array(stamps, np.int64),
        angular_velocity=np.array(gyro, np.float64),
        linear_acceleration=np.array(accel, np.float64),
        frame_id=frame_id or msgs[0].header.frame_id,
    )


def imu_to_msgs(imu: ImuSamples) -> list[Any]:
    """One sensor_msgs/msg/Imu per sample.

    The samples carry no orientation, so orientation_covariance[0] = -1, as REP-145 and the
    message's comment say; the other covariances are zero ("unknown").
    """
    Imu = msg_class("sensor_msgs/msg/Imu")
    Vector3 = msg_class("geometry_msgs/msg/Vector3")
    Quaternion = msg_class("geometry_msgs/msg/Quaternion")
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    msgs = []
    for stamp, w, a in zip(imu.stamps_ns, imu.angular_velocity, imu.linear_acceleration, strict=True):
        msgs.append(
            Imu(
                header=header(int(stamp), imu.frame_id),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=no_orientation.copy(),
                angular_velocity=Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                linear_acceleration_covariance=np.zeros(9),
            )
        )
    return msgs
