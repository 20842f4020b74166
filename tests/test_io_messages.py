"""Images, IMU, camera info and tf: message converters and the transform tree."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores
from scipy.spatial.transform import Rotation

from rugslam.errors import BagError
from rugslam.io.camera_info import camera_info_from_msg, camera_info_to_msg
from rugslam.io.images import image_from_msg, image_to_msg
from rugslam.io.imu import imu_from_msgs, imu_to_msgs
from rugslam.io.messages import convert, header, msg_class
from rugslam.io.tf import TransformTree, tf_message, transforms_from_msg
from rugslam.types import CameraInfo, Image, ImuSamples, StaticTransform

ENCODINGS = {
    "mono8": (np.uint8, None),
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
    "rgba8": (np.uint8, 4),
    "bgra8": (np.uint8, 4),
    "mono16": (np.uint16, None),
    "16UC1": (np.uint16, None),
    "32FC1": (np.float32, None),
    "8UC3": (np.uint8, 3),
    "16SC2": (np.int16, 2),
    "64FC1": (np.float64, None),
}


def random_pixels(dtype: type, channels: int | None, rng: np.random.Generator) -> np.ndarray:
    shape = (5, 7) if channels is None else (5, 7, channels)
    if np.dtype(dtype).kind == "f":
        return rng.normal(size=shape).astype(dtype)
    info = np.iinfo(dtype)
    return rng.integers(info.min, info.max, size=shape, endpoint=True).astype(dtype)


@pytest.mark.parametrize("encoding", list(ENCODINGS))
@pytest.mark.parametrize("bigendian", [False, True])
def test_image_round_trip(encoding: str, bigendian: bool) -> None:
    dtype, channels = ENCODINGS[encoding]
    pixels = random_pixels(dtype, channels, np.random.default_rng(len(encoding)))
    image = Image(1_234_000_000, pixels, encoding, "cam")
    msg = image_to_msg(image, is_bigendian=bigendian)
    assert msg.step == 7 * (channels or 1) * np.dtype(dtype).itemsize
    back = image_from_msg(msg)
    assert (back.stamp_ns, back.encoding, back.frame_id) == (image.stamp_ns, encoding, "cam")
    assert back.data.dtype == np.dtype(dtype) and back.data.shape == pixels.shape
    np.testing.assert_array_equal(back.data, pixels)


def test_image_with_padded_rows_and_big_endian_bytes_decodes_to_known_values() -> None:
    """A 2x2 mono16 image, big-endian, each row padded by 3 bytes: step 7, laid out by hand."""
    data = bytes([0x01, 0x02, 0xFF, 0x00, 9, 9, 9, 0x00, 0x10, 0xAB, 0xCD, 9, 9, 9])
    msg = msg_class("sensor_msgs/msg/Image")(
        header=header(5, "cam"),
        height=2,
        width=2,
        encoding="mono16",
        is_bigendian=1,
        step=7,
        data=np.frombuffer(data, np.uint8),
    )
    np.testing.assert_array_equal(image_from_msg(msg).data, [[0x0102, 0xFF00], [0x0010, 0xABCD]])


def test_image_errors() -> None:
    with pytest.raises(BagError, match="unsupported image encoding 'yuv9'"):
        image_to_msg(Image(0, np.zeros((2, 2), np.uint8), "yuv9"))
    with pytest.raises(BagError, match="rgb8 needs 3 channel"):
        image_to_msg(Image(0, np.zeros((2, 2), np.uint8), "rgb8"))
    with pytest.raises(BagError, match="mono16 needs uint16"):
        image_to_msg(Image(0, np.zeros((2, 2), np.uint8), "mono16"))
    msg = image_to_msg(Image(0, np.zeros((2, 3), np.uint8), "mono8"))
    msg.data = msg.data[:5]
    with pytest.raises(BagError, match="expected height \\* step = 6"):
        image_from_msg(msg)


def test_imu_round_trip_marks_orientation_unknown() -> None:
    rng = np.random.default_rng(3)
    imu = ImuSamples(
        stamps_ns=np.arange(5, dtype=np.int64) * 5_000_000 + 10**9,
        angular_velocity=rng.normal(size=(5, 3)),
        linear_acceleration=rng.normal(size=(5, 3)) + [0, 0, 9.81],
        frame_id="imu_link",
    )
    msgs = imu_to_msgs(imu)
    assert len(msgs) == 5
    assert all(m.orientation_covariance[0] == -1.0 for m in msgs)  # REP-145: no orientation
    back = imu_from_msgs(msgs)
    assert back.frame_id == "imu_link"
    np.testing.assert_array_equal(back.stamps_ns, imu.stamps_ns)
    np.testing.assert_array_equal(back.angular_velocity, imu.angular_velocity)
    np.testing.assert_array_equal(back.linear_acceleration, imu.linear_acceleration)
    assert len(imu_from_msgs([])) == 0


def test_camera_info_round_trip_in_both_spellings() -> None:
    K = np.array([[500.0, 0.0, 320.5], [0.0, 501.0, 240.25], [0.0, 0.0, 1.0]])
    info = CameraInfo(640, 480, K, np.array([0.1, -0.05, 0.001, 0.002, 0.0]), "plumb_bob", "camera_optical")
    msg = camera_info_to_msg(info, 7)
    np.testing.assert_array_equal(msg.p.reshape(3, 4), info.P)
    for m in (msg, convert(msg, Stores.ROS1_NOETIC)):  # ROS 1 spells K and D in upper case
        back = camera_info_from_msg(m)
        assert (back.width, back.height, back.frame_id, back.distortion_model) == (
            640,
            480,
            "camera_optical",
            "plumb_bob",
        )
        np.testing.assert_array_equal(back.K, K)
        np.testing.assert_array_equal(back.D, info.D)
    assert convert(msg, Stores.ROS1_NOETIC).header.seq == 0
    msg.k = np.zeros(9)
    with pytest.raises(BagError, match="uncalibrated"):
        camera_info_from_msg(msg)


def pose(rpy_deg: tuple[float, float, float], xyz: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def test_tf_message_round_trip() -> None:
    transforms = [
        StaticTransform("base_link", "lidar", pose((0, 0, 90), (0.1, 0.0, 0.5))),
        StaticTransform("/base_link", "imu", pose((180, 0, 0), (0.0, 0.02, 0.1))),
    ]
    back = transforms_from_msg(tf_message(transforms, 42))
    assert [(t.parent, t.child) for t in back] == [("base_link", "lidar"), ("base_link", "imu")]
    for t, b in zip(transforms, back, strict=True):
        np.testing.assert_allclose(b.T, t.T, atol=1e-12)


def test_transform_tree_composes_against_a_hand_computed_product() -> None:
    # base_link -> lidar: yaw 90 deg, lifted 0.5 m; base_link -> camera: the optical rotation.
    T_base_lidar = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0, 0, 0, 1]])
    T_base_camera = np.array(
        [[0.0, 0.0, 1.0, 0.2], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.3], [0, 0, 0, 1]]
    )
    T_map_base = pose((0, 0, 0), (10.0, 0.0, 0.0))
    tree = TransformTree(
        [
            StaticTransform("base_link", "lidar", T_base_lidar),
            StaticTransform("base_link", "camera", T_base_camera),
            StaticTransform("map", "base_link", T_map_base),
        ]
    )
    # T_lidar_camera = inv(T_base_lidar) @ T_base_camera, written out by hand:
    # inv(T_base_lidar) = [[0,1,0,0],[-1,0,0,0.1],[0,0,1,-0.5]]
    expected = np.array([[-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.1], [0.0, -1.0, 0.0, -0.2], [0, 0, 0, 1]])
    np.testing.assert_allclose(tree.lookup("lidar", "camera"), expected, atol=1e-12)
    np.testing.assert_allclose(tree.lookup("camera", "lidar"), np.linalg.inv(expected), atol=1e-12)
    # A point 1 m in front of the camera (optical z) is at base (1.2, 0, 0.3), map (11.2, 0, 0.3).
    np.testing.assert_allclose(tree.lookup("map", "camera") @ [0, 0, 1, 1], [11.2, 0.0, 0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(tree.lookup("lidar", "lidar"), np.eye(4))
    assert tree.frames == ["base_link", "camera", "lidar", "map"]
    tree.add(StaticTransform("base_link", "lidar", np.eye(4)))  # a newer transform replaces the old
    np.testing.assert_allclose(tree.lookup("base_link", "lidar"), np.eye(4))
    assert len(tree.transforms()) == 3
    with pytest.raises(BagError, match="frame 'gps' is not in the transform tree"):
        tree.lookup("gps", "lidar")
    tree.add(StaticTransform("odom", "wheel", np.eye(4)))
    with pytest.raises(BagError, match="no chain of transforms connects 'lidar' and 'wheel'"):
        tree.lookup("lidar", "wheel")
