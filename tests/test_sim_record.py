"""The recorded bag and ground truth are exact: labels, boxes, poses and IMU agree with each
other and with what the simulator computed, and runs are reproducible."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation
from sim_helpers import tiny_scenario

from rugslam.cli import main
from rugslam.io.bag_reader import open_bag
from rugslam.io.camera_info import camera_info_from_msg
from rugslam.io.imu import imu_from_msgs
from rugslam.io.pointcloud2 import pointcloud2_to_array, sweep_from_pointcloud2
from rugslam.io.poses import read_tum
from rugslam.sim import record as record_module
from rugslam.sim.groundtruth import decode_labels, inside_box, read_labels
from rugslam.sim.record import IMU_TOPIC, LIDAR_TOPIC, record
from rugslam.sim.scenario import load_scenario
from rugslam.sim.simulator import build, stream

GRAVITY = np.array([0.0, 0.0, -9.80665])


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A 1 s recording of the tiny scenario with a noise-free lidar (so points lie on surfaces)."""
    out = tmp_path_factory.mktemp("sim") / "run"
    record(tiny_scenario(range_noise_m=0.0), out, progress=False)
    return out


def _sweeps(bag_path: Path) -> list:
    with open_bag(bag_path) as bag:
        return [sweep_from_pointcloud2(msg) for _, _, msg in bag.messages([LIDAR_TOPIC])]


def _objects(run: Path) -> list[dict]:
    with open(run / "ground_truth" / "objects.csv") as f:
        return list(csv.DictReader(f))


def test_output_layout(run):
    gt = run / "ground_truth"
    assert sorted(p.name for p in gt.iterdir()) == [
        "classes.yaml", "imu_poses_tum.txt", "labels", "lidar_poses_tum.txt", "objects.csv", "scenario.yaml",
    ]  # fmt: skip
    assert len(list((gt / "labels").iterdir())) == 10
    with open_bag(run / "bag") as bag:
        topics = bag.topics()
    assert {"/lidar/points", "/camera/image_raw", "/camera/camera_info", "/imu/data", "/tf_static",
            "/ground_truth/odom"} <= set(topics)  # fmt: skip
    # the effective scenario loads again and is the one that ran
    assert load_scenario(gt / "scenario.yaml") == tiny_scenario(range_noise_m=0.0)


def test_bag_clouds_are_the_simulated_clouds_and_labels_align(run):
    sim = build(load_scenario(run / "ground_truth" / "scenario.yaml"))
    sweeps = _sweeps(run / "bag")
    assert len(sweeps) == sim.n_sweeps == 10
    for k in (0, 5, 9):
        t = sim.sweep_start_s(k)
        scan = sim.lidar.scan(
            sim.world, sim.actors, sim.robot, t, sim.stamp_ns(t), stream(sim.scenario.seed, "lidar", k)
        )
        got = sweeps[k]
        assert got.stamp_ns == scan.sweep.stamp_ns and got.frame_id == "lidar"
        assert np.array_equal(got.xyz.astype(np.float32), scan.sweep.xyz.astype(np.float32))
        assert np.array_equal(got.xyz, scan.sweep.xyz)  # the simulator's xyz is float32-exact
        for name in ("time", "intensity", "ring"):
            assert np.array_equal(getattr(got, name), getattr(scan.sweep, name))
        semantic, instance = decode_labels(read_labels(run / "ground_truth" / "labels" / f"{k:06d}.label"))
        assert len(semantic) == len(got)
        assert np.array_equal(semantic, scan.semantic)
        ids = np.array([0] + [a.instance for a in sim.actors.actors])
        assert np.array_equal(instance, ids[scan.actor + 1])


def test_instance_points_lie_in_their_box_at_their_own_time(run):
    sim = build(load_scenario(run / "ground_truth" / "scenario.yaml"))
    lidar_poses = read_tum(run / "ground_truth" / "lidar_poses_tum.txt")
    checked = 0
    for k, sweep in enumerate(_sweeps(run / "bag")):
        assert abs(int(lidar_poses.stamps_ns[k]) - sweep.stamp_ns) < 1000
        _, instance = decode_labels(read_labels(run / "ground_truth" / "labels" / f"{k:06d}.label"))
        t = sim.sweep_start_s(k) + sweep.time.astype(np.float64)
        T = sim.robot.poses(t) @ sim.rig.T_base_lidar
        world = np.einsum("nij,nj->ni", T[:, :3, :3], sweep.xyz) + T[:, :3, 3]
        for m, actor in enumerate(sim.actors.actors):
            mine = instance == actor.instance
            centres, yaws = sim.actors.boxes(t[mine])
            assert np.all(inside_box(world[mine], centres[:, m], actor.size, yaws[:, m], margin=0.05))
            # in fact they lie on its surface to float32 precision
            assert np.all(inside_box(world[mine], centres[:, m], actor.size, yaws[:, m], margin=0.001))
            checked += mine.sum()
    assert checked > 500


def test_motion_distortion_is_present(run):
    sim = build(load_scenario(run / "ground_truth" / "scenario.yaml"))
    sweep = _sweeps(run / "bag")[-1]
    assert sweep.time.min() < 1e-4 and sweep.time.max() > 0.099
    t0 = sim.sweep_start_s(len(_sweeps(run / "bag")) - 1)
    first, last = sim.robot.poses(t0 + np.array([sweep.time.min(), sweep.time.max()])) @ sim.rig.T_base_lidar
    assert np.linalg.norm(first[:3, 3] - last[:3, 3]) > 0.05


def test_object_rows_count_the_labelled_points(run):
    rows = _objects(run)
    assert len(rows) == 10 * 4
    for k in range(10):
        _, instance = decode_labels(read_labels(run / "ground_truth" / "labels" / f"{k:06d}.label"))
        for row in (r for r in rows if int(r["frame"]) == k):
            assert int(row["lidar_points"]) == np.count_nonzero(instance == int(row["id"]))
    assert any(int(r["lidar_points"]) > 100 for r in rows if r["id"] == "1")  # the followed actor is seen


def test_box_centres_project_inside_their_image_boxes(run):
    with open_bag(run / "bag") as bag:
        info = camera_info_from_msg(next(msg for _, _, msg in bag.messages(["/camera/camera_info"])))
        tree = bag.transform_tree()
    T_base_lidar = tree.lookup("base_link", "lidar")
    T_base_camera = tree.lookup("base_link", "camera")
    lidar_poses = read_tum(run / "ground_truth" / "lidar_poses_tum.txt")
    visible = 0
    for row in _objects(run):
        if row["visible_camera"] != "1":
            assert row["u_min"] == ""
            continue
        k = int(row["frame"])
        T_map_camera = lidar_poses.poses[k] @ np.linalg.inv(T_base_lidar) @ T_base_camera
        centre = np.array([float(row[c]) for c in "xyz"])
        p = np.linalg.inv(T_map_camera) @ np.r_[centre, 1.0]
        if p[2] <= 0:
            continue
        u, v = (info.K @ p[:3])[:2] / p[2]
        if not (0 <= u < info.width and 0 <= v < info.height):
            continue
        assert float(row["u_min"]) <= u <= float(row["u_max"]) and float(row["v_min"]) <= v <= float(
            row["v_max"]
        )
        visible += 1
    assert visible >= 5


def test_noise_free_imu_integrates_to_the_imu_poses(tmp_path):
    out = tmp_path / "imu"
    scenario = tiny_scenario(duration_s=10.0, camera=False, columns=16, beams=4)
    scenario.sensors.imu.noise_free = True
    record(scenario, out, progress=False)
    with open_bag(out / "bag") as bag:
        imu = imu_from_msgs(msg for _, _, msg in bag.messages([IMU_TOPIC]))
    truth = read_tum(out / "ground_truth" / "imu_poses_tum.txt")
    assert len(imu) == len(truth) == 2001
    assert np.abs(imu.stamps_ns - truth.stamps_ns).max() < 1000
    sim = build(scenario)
    start = sim.robot.state(0.0).offset(sim.rig.T_base_imu)
    assert np.allclose(start.poses()[0], truth.poses[0], atol=1e-8)

    # RK4 on (R, v, p) with the samples interpolated by cubic splines
    t = (imu.stamps_ns - imu.stamps_ns[0]) / 1e9
    gyro, accel = CubicSpline(t, imu.angular_velocity), CubicSpline(t, imu.linear_acceleration)
    R, v, p = start.rotation[0], start.velocity[0], start.position[0]
    errors = [0.0]
    for k in range(len(t) - 1):
        h, tau = t[k + 1] - t[k], t[k]
        # rotation: exact exponential of the Simpson-averaged rate; velocity/position: RK4
        w0, w1, w2 = gyro(tau), gyro(tau + h / 2), gyro(tau + h)
        R_mid = R @ Rotation.from_rotvec((5 * w0 + 8 * w1 - w2) / 24 * h).as_matrix()
        R_next = R @ Rotation.from_rotvec((w0 + 4 * w1 + w2) / 6 * h).as_matrix()
        a0 = R @ accel(tau) + GRAVITY
        a1 = R_mid @ accel(tau + h / 2) + GRAVITY
        a2 = R_next @ accel(tau + h) + GRAVITY
        p = p + h * v + h**2 / 6 * (a0 + 2 * a1)
        v = v + h / 6 * (a0 + 4 * a1 + a2)
        R = R_next
        errors.append(np.linalg.norm(p - truth.poses[k + 1, :3, 3]))
    assert max(errors) < 0.01, f"IMU dead reckoning drifted {max(errors):.4f} m from the IMU poses"
    assert np.linalg.norm(truth.poses[-1, :3, 3] - truth.poses[0, :3, 3]) > 3.0  # it really moved


def _decoded(bag_path: Path) -> list:
    """Every message of a bag as comparable values (cloud fields, image bytes, reprs)."""
    out = []
    with open_bag(bag_path) as bag:
        for topic, stamp, msg in bag.messages():
            if topic == LIDAR_TOPIC:
                points = pointcloud2_to_array(msg)
                out.append((topic, stamp, [points[n].tobytes() for n in points.dtype.names]))
            elif hasattr(msg, "data") and hasattr(msg, "encoding"):
                out.append((topic, stamp, bytes(msg.data)))
            else:
                out.append((topic, stamp, repr(msg)))
    return out


def _ground_truth(run: Path) -> dict[str, bytes]:
    gt = run / "ground_truth"
    return {str(p.relative_to(gt)): p.read_bytes() for p in sorted(gt.rglob("*")) if p.is_file()}


def test_same_seed_same_run_other_seed_other_run(tmp_path):
    runs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        record(tiny_scenario(seed=seed, duration_s=0.3), tmp_path / name, progress=False)
        runs.append((_decoded(tmp_path / name / "bag"), _ground_truth(tmp_path / name)))
    (bag_a, gt_a), (bag_b, gt_b), (bag_c, gt_c) = runs
    assert bag_a == bag_b and gt_a == gt_b
    files_a = sorted(p for p in (tmp_path / "a" / "bag").iterdir())
    assert [p.read_bytes() for p in files_a] == [  # byte for byte, padding included
        (tmp_path / "b" / "bag" / p.name).read_bytes() for p in files_a
    ]
    assert bag_a != bag_c
    assert gt_a["lidar_poses_tum.txt"] != gt_c["lidar_poses_tum.txt"]


def _at_third_sweep(monkeypatch, action) -> None:
    """Run ``action()`` while the recorder labels its third sweep."""
    calls = {"n": 0}
    original = record_module._labels

    def labels(sim, scan):
        calls["n"] += 1
        if calls["n"] == 3:
            action()
        return original(sim, scan)

    monkeypatch.setattr(record_module, "_labels", labels)


def test_failed_run_leaves_no_final_files(tmp_path, monkeypatch):
    def abort():
        raise KeyboardInterrupt  # a hard abort (second Ctrl-C) or any exception

    _at_third_sweep(monkeypatch, abort)
    with pytest.raises(KeyboardInterrupt):
        record(tiny_scenario(duration_s=0.5), tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "bag").exists() and not (tmp_path / "out" / "ground_truth").exists()
    assert not [p for p in (tmp_path / "out").rglob("*") if p.is_file()]


def test_ctrl_c_keeps_a_consistent_prefix(tmp_path, monkeypatch):
    """The first Ctrl-C finishes the sweep in progress; bag and ground truth agree on it."""
    import os
    import signal

    _at_third_sweep(monkeypatch, lambda: os.kill(os.getpid(), signal.SIGINT))
    summary = record(tiny_scenario(duration_s=0.6), tmp_path / "out", progress=False)
    assert summary.interrupted and summary.sweeps == 3
    gt = tmp_path / "out" / "ground_truth"
    assert len(sorted((gt / "labels").glob("*.label"))) == 3
    assert len(read_tum(gt / "lidar_poses_tum.txt")) == 3
    with open_bag(tmp_path / "out" / "bag") as reader:
        assert reader.topics()["/lidar/points"].count == 3
        imu_count = reader.topics()["/imu/data"].count
    assert imu_count == len(read_tum(gt / "imu_poses_tum.txt"))


def test_cli_sim_demo_and_bad_name(tmp_path, capsys):
    assert main(["sim", "demo", "-o", str(tmp_path / "demo"), "--duration", "0.2", "--seed", "11", "-q"]) == 0
    printed = capsys.readouterr().out
    assert "scenario demo (seed 11)" in printed and "2 sweeps" in printed
    assert len(read_tum(tmp_path / "demo" / "ground_truth" / "lidar_poses_tum.txt")) == 2
    assert load_scenario(tmp_path / "demo" / "ground_truth" / "scenario.yaml").seed == 11
    assert main(["sim", "nosuch", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown scenario 'nosuch'" in err[0] and "sim00" in err[0]


def test_ros1_recording_reads_back_like_mcap(tmp_path):
    """--format ros1 writes OUT/bag/NAME.bag carrying the same clouds and images as mcap."""
    scenario = tiny_scenario(seed=3, duration_s=0.3)
    summary = record(scenario, tmp_path / "ros1", fmt="ros1", progress=False)
    record(scenario, tmp_path / "mcap", progress=False)
    assert summary.bag.suffix == ".bag" and summary.bag.is_file()

    def sensor_data(bag):
        return [(t, s, v) for t, s, v in _decoded(bag) if not isinstance(v, str)]

    assert sensor_data(summary.bag) == sensor_data(tmp_path / "mcap" / "bag")
    with open_bag(summary.bag) as ros1, open_bag(tmp_path / "mcap" / "bag") as mcap:
        assert ros1.format == "ROS1"
        counts = [{t: i.count for t, i in bag.topics().items()} for bag in (ros1, mcap)]
    assert counts[0] == counts[1]
