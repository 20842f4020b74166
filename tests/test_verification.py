"""Registrations judged by evidence that can fail, recovered from other guesses; the lidar-only
real recording mapped with defaults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rugslam.config import Config, SlamConfig
from rugslam.eval.trajectory import evaluate
from rugslam.geometry import rotation_angle, transform_points
from rugslam.io.poses import read_tum
from rugslam.pipeline import run_map
from rugslam.slam.registration import AdaptiveThreshold, RegistrationSettings, Target
from rugslam.slam.trajectory_check import implausible_motion
from rugslam.slam.verification import (
    CheckSettings,
    Verifier,
    aligned_fraction,
    is_degenerate,
    least_spread_directions,
    yaw_turn,
)
from rugslam.slam.voxel_target import VoxelTarget
from rugslam.types import Trajectory


def _room(seed: int = 0) -> np.ndarray:
    """An asymmetric walled yard with a few boxes: (N, 3) points, metres."""
    rng = np.random.default_rng(seed)
    parts = []
    for x0, y0, x1, y1 in [(-20, -12, 25, -12), (25, -12, 25, 15), (25, 15, -20, 15), (-20, 15, -20, -12)]:
        t = rng.uniform(0, 1, 4000)
        z = rng.uniform(0, 4, 4000)
        parts.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0), z]))
    parts.append(np.column_stack([rng.uniform(-20, 25, 6000), rng.uniform(-12, 15, 6000), np.zeros(6000)]))
    for cx, cy, s in [(5, 3, 2.0), (-8, -5, 1.5), (15, 8, 3.0), (-3, 9, 1.0)]:
        box = rng.uniform(-s / 2, s / 2, (1500, 3)) + [cx, cy, s / 2]
        parts.append(box)
    return np.concatenate(parts)


def _settings(**changes) -> CheckSettings:
    return CheckSettings.from_config(SlamConfig(**changes))


@pytest.fixture(scope="module")
def scene():
    points = _room()
    target = Target(points, RegistrationSettings(voxel_m=0.25))
    truth = yaw_turn(math.radians(40.0))
    truth[:3, 3] = [1.5, -0.8, 0.0]
    source = transform_points(np.linalg.inv(truth), _room(seed=1))  # the same place, seen from `truth`
    source = source[np.linalg.norm(source, axis=1) < 30]
    keep = np.unique(np.floor(source / 0.5), axis=0, return_index=True)[1]
    source = source[np.sort(keep)]
    return target, source, truth


def test_aligned_fraction_tells_right_from_wrong(scene):
    target, source, truth = scene
    right = aligned_fraction(source, truth, target, 0.5)
    wrong = aligned_fraction(source, truth @ yaw_turn(math.radians(25.0)), target, 0.5)
    # the floor stays on its plane under any yaw: the bar is relative to what right ones score
    assert right > 0.9 and wrong < 0.75 * right, (right, wrong)


def test_aligned_fraction_on_the_voxel_map_tells_right_from_wrong(scene):
    """The same evidence against the odometry's incremental target (its voxel means)."""
    _, source, truth = scene
    target = VoxelTarget(RegistrationSettings(method="vgicp", voxel_m=0.25, vgicp_voxel_m=0.5), horizon=10)
    target.insert(_room(), np.eye(4))
    right = aligned_fraction(source, truth, target, 0.5)
    wrong = aligned_fraction(source, truth @ yaw_turn(math.radians(25.0)), target, 0.5)
    assert right > 0.9 and wrong < 0.75 * right, (right, wrong)


def test_least_spread_directions_match_eigh():
    """The closed-form normals are numpy's smallest eigenvectors (up to sign), planes, lines
    and blobs alike; no spread gives the x axis."""
    rng = np.random.default_rng(7)
    shapes = rng.choice([1.0, 0.3, 0.01, 1e-4], size=(3000, 3))
    points = rng.normal(size=(3000, 6, 3)) * shapes[:, None, :]
    rotations = np.linalg.qr(rng.normal(size=(3000, 3, 3)))[0]
    points = np.einsum("mij,mkj->mki", rotations, points) + rng.uniform(-50, 50, (3000, 1, 3))
    spread = points - points.mean(axis=1, keepdims=True)
    S = np.einsum("mki,mkj->mij", spread, spread)
    values, vectors = np.linalg.eigh(S)
    normals = least_spread_directions(S)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    # a normal is defined where the smallest eigenvalue stands apart (relative to the largest:
    # a line's two tiny eigenvalues are only known to rounding of the large one)
    single = values[:, 1] - values[:, 0] > 1e-4 * values[:, 2]
    assert single.mean() > 0.5
    cosine = np.abs(np.einsum("mi,mi->m", normals, vectors[:, :, 0]))
    np.testing.assert_allclose(cosine[single], 1.0, atol=1e-6)
    np.testing.assert_array_equal(least_spread_directions(np.zeros((2, 3, 3))), [[1, 0, 0], [1, 0, 0]])


def test_a_prediction_40_degrees_off_is_recovered(scene):
    """From the identity (40 deg and 1.7 m off) a tight threshold does not reach the truth;
    the verifier notices and a turned guess finds it."""
    target, source, truth = scene
    verifier = Verifier(_settings())
    prepared = Target(source, RegistrationSettings(voxel_m=0.5), downsample=False)
    assert verifier.run(prepared, source, target, truth, truth, threshold_m=1.0).ok  # the run so far
    outcome = verifier.run(prepared, source, target, np.eye(4), np.eye(4), threshold_m=1.0)
    assert outcome.ok and outcome.recovered and outcome.attempts > 1
    E = np.linalg.inv(truth) @ outcome.registration.T_target_source
    assert np.linalg.norm(E[:3, 3]) < 0.05 and math.degrees(rotation_angle(E[:3, :3])) < 0.3


def test_without_recovery_the_sweep_fails_instead_of_passing(scene):
    target, source, truth = scene
    verifier = Verifier(_settings(recovery=False))
    prepared = Target(source, RegistrationSettings(voxel_m=0.5), downsample=False)
    assert verifier.run(prepared, source, target, truth, truth, threshold_m=1.0).ok  # the run so far
    outcome = verifier.run(prepared, source, target, np.eye(4), np.eye(4), threshold_m=1.0)
    assert not outcome.ok and outcome.registration is None and outcome.verified is not None


def test_imu_disagreement_fails_a_registration(scene):
    """A registration the IMU contradicts by 10 degrees does not pass, however well it aligns."""
    target, source, truth = scene
    verifier = Verifier(_settings(recovery_yaw_step_rad=0.0))
    prepared = Target(source, RegistrationSettings(voxel_m=0.5), downsample=False)
    R_imu = (truth @ yaw_turn(math.radians(10.0)))[:3, :3]
    outcome = verifier.run(prepared, source, target, truth, np.eye(4), threshold_m=1.0, R_imu=R_imu)
    assert not outcome.ok
    assert outcome.verified.imu_disagreement_rad == pytest.approx(math.radians(10.0), abs=0.01)
    agreeing = verifier.run(prepared, source, target, truth, np.eye(4), 1.0, R_imu=truth[:3, :3])
    assert agreeing.ok


def test_threshold_has_a_ceiling():
    threshold = AdaptiveThreshold(2.0, 0.1, 100.0, floor_m=0.25, ceiling_m=3.0)
    for _ in range(5):
        threshold.update(np.eye(4), yaw_turn(math.radians(30.0)))  # 52 m at 100 m range
    assert threshold.value_m == 3.0
    unbounded = AdaptiveThreshold(2.0, 0.1, 100.0, floor_m=0.25)
    unbounded.update(np.eye(4), yaw_turn(math.radians(30.0)))
    assert unbounded.value_m > 100.0


def test_degeneracy_from_the_information():
    info = np.diag([1e4, 1e4, 1e4, 1e4, 1e4, 1.0])  # z barely constrained
    assert is_degenerate(info, 1e-3) and not is_degenerate(np.eye(6) * 1e4, 1e-3)


def test_real_lidar_only_recording_with_defaults(shared_data, tmp_path):
    """The issue's case: 2 Hz, no IMU, no point times, fast turns. Defaults, nothing changed."""
    bag = shared_data / "balm_lidar" / "bag"
    reference = read_tum(shared_data / "balm_lidar" / "reference_tum.txt")
    run = run_map(bag, tmp_path, Config())
    poses = read_tum(tmp_path / "poses_tum.txt")
    errors = evaluate(poses, reference)
    assert errors.ate.rmse < 0.10, errors.ate.rmse  # 0.022 measured; 5.6 m before
    length = np.linalg.norm(np.diff(poses.poses[:, :3, 3], axis=0), axis=1).sum()
    ref_length = np.linalg.norm(np.diff(reference.poses[:, :3, 3], axis=0), axis=1).sum()
    assert abs(length / ref_length - 1) < 0.02, (length, ref_length)
    assert run.failed_registrations == 0


def test_a_jump_in_the_trajectory_is_called_implausible():
    stamps = np.arange(10, dtype=np.int64) * 100_000_000
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, 0, 3] = np.arange(10) * 0.1  # 1 m/s
    assert implausible_motion(Trajectory(stamps, poses), 20.0, 4.0) == []
    poses[6:, 0, 3] += 5.0  # 50 m/s between sweeps 5 and 6
    poses[8:, :3, :3] = yaw_turn(1.0)[:3, :3]  # 10 rad/s between 7 and 8
    found = implausible_motion(Trajectory(stamps, poses), 20.0, 4.0)
    assert len(found) == 2 and "after sweep 5" in found[0] and "after sweep 7" in found[1]


def test_inspect_says_what_a_bag_without_imu_means(shared_data):
    from rugslam.io.inspect import inspect_bag

    text = inspect_bag(shared_data / "balm_lidar" / "bag").format()
    assert "no IMU: `rugslam map` runs lidar-only odometry" in text


def test_real_kitti_scans_match_plain_scan_to_scan(shared_data, tmp_path):
    """Six real HDL-64E scans (no IMU, no time field) as a bag, mapped with defaults: each
    scan-to-scan motion within 2 cm of small_gicp's own estimate (1.25 cm measured)."""
    import sys

    from conftest import REPO

    sys.path.insert(0, str(REPO / "tools"))
    from bench_real import kitti

    found = kitti(shared_data, tmp_path)
    assert found["pairs"] == 5 and found["max_cm"] < 2.0 and found["max_deg"] < 0.2
    assert 0.5 < found["mean_step_m"] < 1.0  # the car drives about 0.7 m a scan


def test_points_beyond_the_maps_reach_do_not_fail_a_right_registration(scene):
    """A robot that comes out onto open ground sees far, beyond the local map's radius, where the
    map holds nothing (sim05 failed 230 of its 300 sweeps so, ATE 1.12 m): within reach the
    sweep is as aligned as ever, and only that is judged."""
    target, source, truth = scene
    rng = np.random.default_rng(3)
    far = 2 * len(source)  # open ground at 35-80 m, twice the near sweep
    angle, distance = rng.uniform(0, 2 * np.pi, far), rng.uniform(35.0, 80.0, far)
    ground = np.column_stack([distance * np.cos(angle), distance * np.sin(angle), np.zeros(far)])
    seen_far = np.concatenate([source, ground])
    prepared = Target(source, RegistrationSettings(voxel_m=0.5), downsample=False)
    wide = Target(seen_far, RegistrationSettings(voxel_m=0.5), downsample=False)
    for reach, passes in ((30.0, True), (1000.0, False)):  # 1000 m: every point judged
        verifier = Verifier(_settings(map_radius_m=reach))
        for _ in range(3):  # the run so far, near sweeps
            assert verifier.run(prepared, source, target, truth, truth, threshold_m=1.0).ok
        outcome = verifier.run(wide, seen_far, target, truth, truth, threshold_m=1.0)
        assert outcome.ok is passes, (reach, outcome.verified.aligned_fraction, verifier.bar)
        if passes:
            E = np.linalg.inv(truth) @ outcome.registration.T_target_source
            assert np.linalg.norm(E[:3, 3]) < 0.05
