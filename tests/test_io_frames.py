"""iter_frames and find_topics on a small bag written here."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from rugslam.errors import BagError
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.frames import find_topics, iter_frames
from rugslam.io.images import image_to_msg
from rugslam.io.imu import imu_to_msgs
from rugslam.types import CameraInfo, Image, ImuSamples, Sweep

T0 = 1_600_000_000_000_000_000
MS = 1_000_000
N_SWEEPS = 8
SWEEP_STARTS = [T0 + k * 100 * MS for k in range(N_SWEEPS)]  # 10 Hz
IMU_STAMPS = np.array([T0 - 50 * MS + i * 5 * MS for i in range(180)], np.int64)  # 200 Hz, -0.05 .. 0.845 s
IMU_GAP = (T0 + 220 * MS, T0 + 260 * MS)  # 40 ms without IMU inside sweep 2
SHUFFLED = 40  # samples 40 and 41 are recorded in swapped order
REPEATED = 70  # sample 70 is recorded twice
CAMERA_STAMPS = [T0 + 13 * MS + k * 66_666_667 for k in range(13)]  # 15 Hz, offset 13 ms
CAMERA_GAP = (T0 + 560 * MS, T0 + 760 * MS)  # camera drops out around sweeps 6 and 7
CAMERA_LATENCY = 30 * MS  # images reach the recorder 30 ms after their stamp


def point_times() -> np.ndarray:
    return np.linspace(0.0, 0.099, 64, dtype=np.float32)


def sweep_end(start: int) -> int:
    return start + int(round(float(point_times().max()) * 1e9))


@pytest.fixture(scope="module")
def frames_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("frames") / "frames_mcap"
    rng = np.random.default_rng(11)
    imu_stamps = IMU_STAMPS[(IMU_STAMPS < IMU_GAP[0]) | (IMU_STAMPS > IMU_GAP[1])]
    imu = ImuSamples(imu_stamps, rng.normal(size=(len(imu_stamps), 3)), rng.normal(size=(len(imu_stamps), 3)))
    msgs = imu_to_msgs(imu)
    log_times = list(imu_stamps)
    log_times[SHUFFLED], log_times[SHUFFLED + 1] = log_times[SHUFFLED + 1], log_times[SHUFFLED]
    with BagWriter(path) as bag:
        for stamp, msg in zip(log_times, msgs, strict=True):
            bag.write("/imu/data", msg, int(stamp))
        bag.write("/imu/data", msgs[REPEATED], int(imu_stamps[REPEATED]))
        for k, start in enumerate(SWEEP_STARTS):
            xyz = np.full((64, 3), float(k))
            bag.write_sweep("/points_raw", Sweep(start, xyz, time=point_times()))
        for stamp in CAMERA_STAMPS:
            if not CAMERA_GAP[0] <= stamp <= CAMERA_GAP[1]:
                image = Image(stamp, np.full((4, 6), stamp % 251, np.uint8), "mono8")
                bag.write("/camera/image_raw", image_to_msg(image), stamp + CAMERA_LATENCY)
        bag.write_camera_info("/camera/camera_info", T0, CameraInfo(6, 4, np.eye(3)))
        bag.write_sweep("/points_filtered", Sweep(T0, np.zeros((1, 3))))
    return path


def expected_imu_window(k: int) -> np.ndarray:
    start = SWEEP_STARTS[k - 1] if k else SWEEP_STARTS[0]
    stamps = IMU_STAMPS[(IMU_STAMPS < IMU_GAP[0]) | (IMU_STAMPS > IMU_GAP[1])]
    return stamps[(stamps >= start) & (stamps <= sweep_end(SWEEP_STARTS[k]))]


def expected_image_stamp(k: int, max_offset_ns: int) -> int | None:
    stamps = [s for s in CAMERA_STAMPS if not CAMERA_GAP[0] <= s <= CAMERA_GAP[1]]
    best = min(stamps, key=lambda s: abs(s - SWEEP_STARTS[k]))
    return best if abs(best - SWEEP_STARTS[k]) <= max_offset_ns else None


def test_each_frame_has_exactly_the_expected_imu_window_and_image(
    frames_bag: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="rugslam.io.frames"), open_bag(frames_bag) as bag:
        frames = list(
            iter_frames(bag, "/points_raw", "/imu/data", "/camera/image_raw", max_image_offset_s=0.03)
        )
    assert len(frames) == N_SWEEPS
    images_seen = 0
    for k, frame in enumerate(frames):
        assert frame.sweep.stamp_ns == SWEEP_STARTS[k]
        assert np.all(frame.sweep.xyz == k)
        np.testing.assert_array_equal(frame.imu.stamps_ns, expected_imu_window(k))
        assert np.all(np.diff(frame.imu.stamps_ns) > 0)  # sorted, the repeated sample dropped
        assert frame.imu.angular_velocity.shape == (len(frame.imu), 3)
        expected = expected_image_stamp(k, 30 * MS)
        if expected is None:
            assert frame.image is None, k
        else:
            images_seen += 1
            assert frame.image.stamp_ns == expected, k
            assert np.all(frame.image.data == expected % 251)
    assert images_seen == 6 and frames[6].image is None and frames[7].image is None
    # Frame 2 straddles the IMU gap; frame 1's window is the full 0.2 s at 200 Hz.
    assert len(frames[1].imu) == 40 and len(frames[2].imu) == 40 - 9
    warnings = [r.getMessage() for r in caplog.records]
    assert sum("out of order" in w for w in warnings) == 1
    assert sum("repeated IMU stamps" in w for w in warnings) == 1


def test_frames_stream_rather_than_load_the_bag(frames_bag: Path) -> None:
    with open_bag(frames_bag) as bag:
        total = bag.message_count
        consumed = 0
        messages = bag.messages

        def counting(*args, **kwargs):
            nonlocal consumed
            for item in messages(*args, **kwargs):
                consumed += 1
                yield item

        bag.messages = counting  # type: ignore[method-assign]
        first = next(iter_frames(bag, "/points_raw", "/imu/data", "/camera/image_raw"))
    assert first.sweep.stamp_ns == SWEEP_STARTS[0]
    assert consumed < total / 2


def test_frames_without_imu_or_camera(frames_bag: Path) -> None:
    with open_bag(frames_bag) as bag:
        frames = list(iter_frames(bag, "/points_raw", None))
    assert [len(f.imu) for f in frames] == [0] * N_SWEEPS and all(f.image is None for f in frames)
    with open_bag(frames_bag) as bag, pytest.raises(BagError, match="no topic '/velodyne_points'"):
        next(iter_frames(bag, "/velodyne_points", "/imu/data"))


def test_find_topics_by_type_and_name(frames_bag: Path) -> None:
    with open_bag(frames_bag) as bag:
        found = find_topics(bag)
        assert (found.lidar, found.imu) == ("/points_raw", "/imu/data")  # points_raw beats points_filtered
        assert (found.camera, found.camera_info) == ("/camera/image_raw", "/camera/camera_info")
        assert find_topics(bag, lidar="/points_filtered").lidar == "/points_filtered"
        with pytest.raises(BagError, match="carries sensor_msgs/msg/Imu, not a lidar message"):
            find_topics(bag, lidar="/imu/data")
