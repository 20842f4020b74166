"""Where the sensors sit on the robot: base_link -> lidar, imu, camera (optical frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rugslam.sim.rotations import R_BODY_OPTICAL, extrinsic
from rugslam.sim.scenario import SensorRig
from rugslam.types import StaticTransform

BASE_FRAME = "base_link"
MAP_FRAME = "map"
LIDAR_FRAME = "lidar"
IMU_FRAME = "imu"
CAMERA_FRAME = "camera"  # optical: z forward, x right, y down


@dataclass
class Rig:
    """Extrinsics as 4x4 T_base_link_sensor."""

    T_base_lidar: np.ndarray
    T_base_imu: np.ndarray
    T_base_camera: np.ndarray  # the optical frame

    @staticmethod
    def from_spec(spec: SensorRig) -> Rig:
        body = extrinsic(spec.camera_extrinsic.xyz_m, spec.camera_extrinsic.rpy_deg)
        optical = np.eye(4)
        optical[:3, :3] = R_BODY_OPTICAL
        return Rig(
            T_base_lidar=extrinsic(spec.lidar_extrinsic.xyz_m, spec.lidar_extrinsic.rpy_deg),
            T_base_imu=extrinsic(spec.imu_extrinsic.xyz_m, spec.imu_extrinsic.rpy_deg),
            T_base_camera=body @ optical,
        )

    def static_transforms(self) -> list[StaticTransform]:
        """What /tf_static publishes."""
        return [
            StaticTransform(BASE_FRAME, LIDAR_FRAME, self.T_base_lidar),
            StaticTransform(BASE_FRAME, IMU_FRAME, self.T_base_imu),
            StaticTransform(BASE_FRAME, CAMERA_FRAME, self.T_base_camera),
        ]
