"""sensor_msgs/CameraInfo <-> :class:`rugslam.types.CameraInfo`."""

from __future__ import annotations

from typing import Any

import numpy as np

from rugslam.errors import BagError
from rugslam.io.messages import field, header, msg_class
from rugslam.types import CameraInfo


def camera_info_from_msg(msg: Any) -> CameraInfo:
    """Intrinsics of a CameraInfo message (ROS 1 spells K/D in upper case, ROS 2 in lower)."""
    K = np.asarray(field(msg, "k"), np.float64).reshape(3, 3)
    if K[2, 2] == 0.0:
        raise BagError(f"camera_info for {msg.header.frame_id!r} is uncalibrated (K is all zeros)")
    return CameraInfo(
        width=int(msg.width),
        height=int(msg.height),
        K=K,
        D=np.asarray(field(msg, "d"), np.float64).copy(),
        distortion_model=msg.distortion_model,
        frame_id=msg.header.frame_id,
    )


def camera_info_to_msg(info: CameraInfo, stamp_ns: int) -> Any:
    """A sensor_msgs/msg/CameraInfo of a monocular camera: R = I, P = [K | 0], no binning or ROI."""
    roi = msg_class("sensor_msgs/msg/RegionOfInterest")(
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return msg_class("sensor_msgs/msg/CameraInfo")(
        header=header(stamp_ns, info.frame_id),
        height=int(info.height),
        width=int(info.width),
        distortion_model=info.distortion_model,
        d=np.asarray(info.D, np.float64).reshape(-1).copy(),
        k=np.asarray(info.K, np.float64).reshape(9).copy(),
        r=np.eye(3).reshape(9),
        p=info.P.reshape(12).astype(np.float64),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
