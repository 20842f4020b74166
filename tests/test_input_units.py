"""Inputs in the wrong units are refused before the run, in one line naming the switch; with the
switch set, the run maps as well as the original."""

from __future__ import annotations

import dataclasses

import pytest
from odometry_sim import small_recording

from rugslam.cli import main
from rugslam.eval.trajectory import evaluate
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.frames import iter_frames
from rugslam.io.plausibility import first_imu, gravity_tracking_error_deg
from rugslam.io.poses import read_tum
from rugslam.types import ImuSamples

SWEEPS = 25


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return small_recording(tmp_path_factory)


def _mutated(recording, path, time_scale=1.0, gyro_scale=1.0, accel_scale=1.0, imu_offset_ns=0) -> None:
    """The recording's first sweeps with point times, gyro, acceleration or IMU stamps altered."""
    with open_bag(recording / "bag") as bag, BagWriter(path) as out:
        out.write_tf_static(bag.static_transforms(), 0)
        for k, frame in enumerate(iter_frames(bag, "/lidar/points", "/imu/data")):
            if k >= SWEEPS:
                break
            sweep = frame.sweep
            out.write_sweep("/lidar/points", dataclasses.replace(sweep, time=sweep.time * time_scale))
            keep = frame.imu.stamps_ns >= sweep.stamp_ns if k else slice(None)
            imu = frame.imu
            out.write_imu(
                "/imu/data",
                ImuSamples(
                    imu.stamps_ns[keep] + imu_offset_ns,
                    imu.angular_velocity[keep] * gyro_scale,
                    imu.linear_acceleration[keep] * accel_scale,
                ),
            )


CASES = {
    "ms_times": ({"time_scale": 1e3}, "looks like milliseconds", "point_time_scale: 0.001"),
    "ns_times": ({"time_scale": 1e9}, "looks like nanoseconds", "point_time_scale: 1e-09"),
    "accel_in_g": ({"accel_scale": 1 / 9.80665}, "looks like g", "imu_accel_scale: 9.80665"),
    "gyro_in_deg_s": ({"gyro_scale": 57.29578}, "looks like deg/s", "imu_gyro_scale: 0.0174533"),
}


@pytest.mark.parametrize("case", CASES)
def test_wrong_units_are_one_line_naming_the_switch(recording, tmp_path, capsys, case):
    changes, says, switch = CASES[case]
    _mutated(recording, tmp_path / "bag", **changes)
    assert main(["map", str(tmp_path / "bag"), "-o", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and says in err and switch in err, err
    assert not (tmp_path / "out" / "poses_tum.txt").exists()


@pytest.mark.parametrize("case", ["ms_times", "accel_in_g"])
def test_the_named_switch_fixes_the_run(recording, tmp_path, capsys, case):
    changes, _, switch = CASES[case]
    _mutated(recording, tmp_path / "bag", **changes)
    config = tmp_path / "fix.yaml"
    config.write_text(f"io:\n  {switch}\n")
    out = tmp_path / "out"
    assert main(["map", str(tmp_path / "bag"), "-o", str(out), "-q", "--config", str(config)]) == 0
    gt = read_tum(recording / "ground_truth" / "lidar_poses_tum.txt")
    assert evaluate(read_tum(out / "poses_tum.txt"), gt).ate.rmse < 0.03


def test_a_late_imu_clock_is_reported(recording, tmp_path, caplog):
    _mutated(recording, tmp_path / "bag", imu_offset_ns=700_000_000)
    assert main(["map", str(tmp_path / "bag"), "-o", str(tmp_path / "out"), "-q"]) == 0
    assert "io.imu_time_offset_s: -0.7" in caplog.text


def test_gravity_tracking_tells_rad_from_deg(recording):
    """The gyro check's evidence on the untouched recording: read as given (rad/s) the gyro keeps
    gravity where the accelerometer sees it; made 57 times faster, it does not."""
    with open_bag(recording / "bag") as bag:
        samples = first_imu(bag, "/imu/data")
    as_given = gravity_tracking_error_deg(samples, 1.0)
    assert as_given < 10.0 and gravity_tracking_error_deg(samples, 57.29578) > 2.0 * as_given
