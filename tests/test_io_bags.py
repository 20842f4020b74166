"""Bags: writing in every format, reading them and real foreign bags, inspect, and bad input."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rugslam.cli import main
from rugslam.errors import BagError
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.camera_info import camera_info_from_msg
from rugslam.io.images import image_from_msg
from rugslam.io.imu import imu_from_msgs
from rugslam.io.inspect import inspect_bag
from rugslam.io.pointcloud2 import sweep_from_pointcloud2
from rugslam.io.tf import matrix_from_msg, transforms_from_msg
from rugslam.types import CameraInfo, Image, ImuSamples, StaticTransform, Sweep

FORMATS = {"mcap": "bag_mcap", "sqlite3": "bag_db3", "ros1": "recording.bag"}
T0 = 1_700_000_000_000_000_000


def yaw_pose(yaw_deg: float, xyz: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def write_sample_bag(path: Path, fmt: str) -> dict:
    """Two sweeps, 0.1 s of IMU at 200 Hz, one image, camera info, tf_static and odometry."""
    rng = np.random.default_rng(7)
    record = {
        "sweeps": [
            Sweep(
                T0 + k * 100_000_000,
                rng.normal(size=(50, 3)).astype(np.float32).astype(np.float64),
                time=np.linspace(0, 0.099, 50, dtype=np.float32),
                intensity=rng.uniform(0, 100, 50).astype(np.float32),
                ring=rng.integers(0, 16, 50).astype(np.uint16),
            )
            for k in range(2)
        ],
        "imu": ImuSamples(
            T0 + np.arange(20, dtype=np.int64) * 5_000_000, rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
        ),
        "image": Image(T0 + 3_000_000, rng.integers(0, 255, (6, 8, 3), dtype=np.uint8), "rgb8", "camera"),
        "info": CameraInfo(8, 6, np.array([[4.0, 0, 4], [0, 4.0, 3], [0, 0, 1]]), np.zeros(5)),
        "tf": [
            StaticTransform("base_link", "lidar", yaw_pose(90, (0.1, 0, 0.5))),
            StaticTransform("base_link", "imu", yaw_pose(0, (0, 0, 0.1))),
        ],
        "odom": yaw_pose(30, (1.0, 2.0, 0.0)),
    }
    with BagWriter(path, fmt) as bag:
        bag.write_tf_static(record["tf"], T0)
        bag.write_camera_info("/camera/camera_info", T0, record["info"])
        bag.write_imu("/imu/data", record["imu"])
        for sweep in record["sweeps"]:
            bag.write_sweep("/points_raw", sweep)
        bag.write_image("/camera/image_raw", record["image"])
        bag.write_odometry(
            "/odom", T0 + 50_000_000, record["odom"], "odom", "base_link", [0.5, 0, 0], [0, 0, 0.1]
        )
    return record


@pytest.fixture(scope="module", params=list(FORMATS))
def sample_bag(request, tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp(request.param) / FORMATS[request.param]
    return path, write_sample_bag(path, request.param)


def test_written_bag_reads_back_exactly(sample_bag: tuple[Path, dict]) -> None:
    path, record = sample_bag
    with open_bag(path) as bag:
        topics = bag.topics()
        assert {name: (t.msgtype, t.count) for name, t in topics.items()} == {
            "/camera/camera_info": ("sensor_msgs/msg/CameraInfo", 1),
            "/camera/image_raw": ("sensor_msgs/msg/Image", 1),
            "/imu/data": ("sensor_msgs/msg/Imu", 20),
            "/odom": ("nav_msgs/msg/Odometry", 1),
            "/points_raw": ("sensor_msgs/msg/PointCloud2", 2),
            "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
        }
        assert (topics["/imu/data"].first_ns, topics["/imu/data"].last_ns) == (T0, T0 + 95_000_000)
        assert topics["/imu/data"].rate_hz == pytest.approx(200.0)
        assert (bag.start_ns, bag.end_ns) == (T0, T0 + 100_000_000)
        messages = list(bag.messages())
        stamps = [stamp for _, stamp, _ in messages]
        assert stamps == sorted(stamps)  # log-time order, though written out of order
        by_topic: dict[str, list] = {}
        for topic, stamp, msg in messages:
            if hasattr(msg, "header"):
                assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec  # log time = header
            by_topic.setdefault(topic, []).append(msg)
        tree = bag.transform_tree()
    for sweep, msg in zip(record["sweeps"], by_topic["/points_raw"], strict=True):
        back = sweep_from_pointcloud2(msg)
        assert back.stamp_ns == sweep.stamp_ns
        for name in ("xyz", "time", "intensity", "ring"):
            np.testing.assert_array_equal(getattr(back, name), getattr(sweep, name))
    imu = imu_from_msgs(by_topic["/imu/data"])
    np.testing.assert_array_equal(imu.stamps_ns, record["imu"].stamps_ns)
    np.testing.assert_array_equal(imu.linear_acceleration, record["imu"].linear_acceleration)
    np.testing.assert_array_equal(image_from_msg(by_topic["/camera/image_raw"][0]).data, record["image"].data)
    np.testing.assert_array_equal(
        camera_info_from_msg(by_topic["/camera/camera_info"][0]).K, record["info"].K
    )
    np.testing.assert_allclose(
        tree.lookup("lidar", "imu"), np.linalg.inv(record["tf"][0].T) @ record["tf"][1].T, atol=1e-12
    )
    odom = by_topic["/odom"][0]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    np.testing.assert_allclose(matrix_from_msg(odom.pose.pose), record["odom"], atol=1e-12)
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (0.5, 0.1)


def test_inspect_a_written_bag(sample_bag: tuple[Path, dict]) -> None:
    path, _ = sample_bag
    summary = inspect_bag(path)
    assert summary.bag_format == {".bag": "ROS1"}.get(
        path.suffix, "ROS2 mcap" if "mcap" in path.name else "ROS2 sqlite3"
    )
    roles = {t.name: t.role for t in summary.topics}
    assert roles == {
        "/camera/camera_info": "camera_info",
        "/camera/image_raw": "camera",
        "/imu/data": "imu",
        "/odom": "odometry",
        "/points_raw": "lidar",
        "/tf_static": "tf",
    }
    (cloud,) = summary.clouds
    assert cloud.point_count == 50 and cloud.point_step == 24
    assert [f[0] for f in cloud.fields] == ["x", "y", "z", "intensity", "ring", "time"]
    assert (summary.sensors.lidar, summary.sensors.imu) == ("/points_raw", "/imu/data")
    assert (summary.sensors.camera, summary.sensors.camera_info) == (
        "/camera/image_raw",
        "/camera/camera_info",
    )
    text = summary.format()
    rows = [line.split() for line in text.splitlines()]
    assert ["/points_raw", "sensor_msgs/msg/PointCloud2", "2", "10.00", "lidar"] in rows
    assert ["ring", "UINT16", "16", "1"] in rows
    assert ["base_link", "->", "lidar", "0.1000", "0.0000", "0.5000", "0.0000", "0.0000", "90.0000"] in rows


def test_messages_of_a_missing_topic_raise(sample_bag: tuple[Path, dict]) -> None:
    with open_bag(sample_bag[0]) as bag, pytest.raises(BagError, match="no topic '/velodyne_points'"):
        next(bag.messages(["/velodyne_points"]))


def test_bare_mcap_file_and_bags_without_definitions(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "m", "mcap")
    bare = shutil.copy(tmp_path / "m" / "m.mcap", tmp_path / "bare.mcap")
    with open_bag(bare) as bag:
        assert bag.format == "ROS2 mcap" and bag.topics(stamps=False)["/imu/data"].count == 20
    for keep in ("", "sensor_msgs/msg/Imu"):  # no definitions at all, and only some
        folder = tmp_path / f"nodefs{len(keep)}"
        write_sample_bag(folder, "sqlite3")
        with sqlite3.connect(folder / f"{folder.name}.db3") as db:
            db.execute("DELETE FROM message_definitions WHERE topic_type != ?", (keep,))
        with open_bag(folder) as bag:
            msgs = {topic: msg for topic, _, msg in bag.messages()}
        assert sweep_from_pointcloud2(msgs["/points_raw"]).xyz.shape == (50, 3)
        assert transforms_from_msg(msgs["/tf_static"])[0].child == "lidar"


def test_writer_is_atomic(tmp_path: Path) -> None:
    target = tmp_path / "out.bag"
    with pytest.raises(RuntimeError), BagWriter(target, "ros1") as bag:
        bag.write_imu("/imu", ImuSamples(np.array([1, 2]), np.zeros((2, 3)), np.zeros((2, 3))))
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []  # neither a half bag nor the temporary is left
    write_sample_bag(target, "ros1")
    write_sample_bag(target, "ros1")  # an existing bag is replaced
    with open_bag(target) as bag:
        assert bag.message_count == 26
    with pytest.raises(BagError, match="must be named \\*.bag"):
        BagWriter(tmp_path / "x.mcap", "ros1")
    with pytest.raises(BagError, match="unknown bag format 'ros3'"):
        BagWriter(tmp_path / "x", "ros3")
    with BagWriter(tmp_path / "y", "mcap") as bag:
        bag.write_sweep("/points", Sweep(5, np.zeros((1, 3))))
        with pytest.raises(BagError, match="already carries sensor_msgs/msg/PointCloud2"):
            bag.write_imu("/points", ImuSamples(np.array([1]), np.zeros((1, 3)), np.zeros((1, 3))))
        with pytest.raises(BagError, match="negative timestamp"):
            bag.write_sweep("/points", Sweep(-5, np.zeros((1, 3))))


# ---------------------------------------------------------------------------------------
# real bags that other tools wrote (counts from ../shared/data/README.md)

REAL_BAGS = {
    "ROS_example.bag": ("ROS1", {"groundtruth": 12765, "ORB-SLAM": 8362, "S-PTAM": 5439}),
    "nav2_turtlebot.mcap": ("ROS2 mcap", {"/odom": 2639, "/tf": 5422, "/tf_static": 1, "/amcl_pose": 135}),
    "tf_example.bag": ("ROS1", {"/tf": 517, "/tf_static": 1}),
    "tf_example": ("ROS2 sqlite3", {"/tf": 517, "/tf_static": 1}),
}


@pytest.mark.parametrize("name", list(REAL_BAGS))
def test_real_bags_have_the_published_counts(shared_data: Path, name: str) -> None:
    fmt, counts = REAL_BAGS[name]
    path = shared_data / "bags" / name
    with open_bag(path) as bag:
        assert bag.format == fmt
        assert {topic: info.count for topic, info in bag.topics(stamps=False).items()} == counts
    text = inspect_bag(path).format()
    for topic, count in counts.items():
        assert any(line.startswith(topic + " ") and f" {count} " in line for line in text.splitlines())


@pytest.mark.parametrize("name", ["tf_example.bag", "tf_example"])
def test_real_tf_example_static_transforms(shared_data: Path, name: str) -> None:
    with open_bag(shared_data / "bags" / name) as bag:
        (static,) = bag.static_transforms()
        n_tf = sum(1 for _ in bag.messages(["/tf"]))
    assert (static.parent, static.child) == ("base_footprint", "base_link")
    np.testing.assert_allclose(static.T, np.eye(4))
    assert n_tf == 517


def test_real_nav2_static_tree(shared_data: Path) -> None:
    with open_bag(shared_data / "bags" / "nav2_turtlebot.mcap") as bag:
        tree = bag.transform_tree()
    assert len(tree.transforms()) == 29
    # base_link -> shell_link (z 0.0942) -> rplidar_link (-0.04, 0, 0.098715, yaw +90 deg)
    T = tree.lookup("base_link", "rplidar_link")
    np.testing.assert_allclose(T[:3, 3], [-0.04, 0.0, 0.0942 + 0.098715], atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-9)


# ---------------------------------------------------------------------------------------
# bad input through the CLI: exit 2, one line on stderr


def _bad_inputs(tmp_path: Path) -> dict[str, Path]:
    text = tmp_path / "x.bag"
    text.write_text("this is not a bag\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    write_sample_bag(tmp_path / "whole.bag", "ros1")
    truncated_ros1 = tmp_path / "half.bag"
    data = (tmp_path / "whole.bag").read_bytes()
    truncated_ros1.write_bytes(data[: len(data) // 2])
    write_sample_bag(tmp_path / "half_mcap", "mcap")
    storage = tmp_path / "half_mcap" / "half_mcap.mcap"
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size // 2])
    return {
        "missing": tmp_path / "nothing_here.bag",
        "text": text,
        "empty folder": empty,
        "truncated ros1": truncated_ros1,
        "truncated mcap": tmp_path / "half_mcap",
        "unknown suffix": shutil.copy(text, tmp_path / "notes.txt"),
    }


def test_cli_inspect_bad_input_is_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    expected = {
        "missing": "no such file or folder",
        "text": "not a readable bag",
        "empty folder": "not a ROS 2 bag folder",
        "truncated ros1": "damaged or truncated",
        "truncated mcap": "damaged or truncated",
        "unknown suffix": "not a bag",
    }
    for case, path in _bad_inputs(tmp_path).items():
        assert main(["inspect", str(path)]) == 2, case
        captured = capsys.readouterr()
        lines = captured.err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("rugslam: error:"), (case, captured.err)
        assert expected[case] in lines[0] and str(path) in lines[0], (case, lines[0])
        assert captured.out == ""


def test_cli_inspect_prints_the_summary(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(shared_data / "bags" / "tf_example")]) == 0
    out = capsys.readouterr().out
    assert "format    ROS2 sqlite3" in out and "base_footprint -> base_link" in out
