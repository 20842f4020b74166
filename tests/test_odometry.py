"""The LIO loop on a simulated recording (8 s, 32-beam lidar, the demo rig's extrinsics), and
its pieces (keyframes, loop closure, the voxel map) on synthetic data.

Bounds were measured on this recording (seed 5) and set at about twice the measured value:
ATE 0.011 m, RPE 0.0077 m and 0.069 deg per sweep, pose_at at 200 Hz 0.011 m; on the ten
fastest-turning sweeps the per-sweep RPE is 0.014 m deskewed against 0.038 m without;
lidar-only (no deskewing) ATE 0.025 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from odometry_sim import small_recording

from rugslam.config import Config
from rugslam.eval.trajectory import align, associated_poses, evaluate, rpe_errors
from rugslam.io.bag_reader import open_bag
from rugslam.io.frames import iter_frames
from rugslam.io.poses import read_tum
from rugslam.mapping.voxel_map import VoxelMap
from rugslam.slam.keyframes import Keyframe, KeyframePolicy, Keyframes, transform_points
from rugslam.slam.loop_closure import LoopDetector
from rugslam.slam.odometry import Odometry, OdometryError
from rugslam.slam.registration import RegistrationSettings
from rugslam.slam.voxel_target import CloudCache, VoxelTarget
from rugslam.types import NS_PER_S, Frame, ImuSamples, Sweep


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return small_recording(tmp_path_factory)


@pytest.fixture(scope="module")
def gt(recording):
    return read_tum(recording / "ground_truth" / "lidar_poses_tum.txt")


def frames_of(recording) -> tuple[list[Frame], np.ndarray]:
    """Every frame of the recording and T_imu_lidar from its /tf_static."""
    with open_bag(recording / "bag") as bag:
        T_imu_lidar = bag.transform_tree().lookup("imu", "lidar")
        return list(iter_frames(bag, "/lidar/points", "/imu/data")), T_imu_lidar


@pytest.fixture(scope="module")
def frames(recording):
    return frames_of(recording)


def run(frames, use_imu: bool = True, **slam) -> Odometry:
    cfg = Config()
    for key, value in slam.items():
        setattr(cfg.slam, key, value)
    frame_list, T_imu_lidar = frames
    odometry = Odometry(cfg.slam, T_imu_lidar, use_imu=use_imu)
    for frame in frame_list:
        odometry.process(frame)
    return odometry


@pytest.fixture(scope="module")
def lio(frames):
    return run(frames)


def test_trajectory_matches_ground_truth(lio, gt):
    est = lio.trajectory()
    assert len(est) == len(gt)
    errors = evaluate(est, gt)
    assert errors.ate.rmse < 0.025
    assert errors.rpe_trans.rmse < 0.015
    assert np.degrees(errors.rpe_rot.rmse) < 0.15


def test_vgicp_registers_to_the_incremental_voxel_map(frames, gt):
    """registration_method vgicp: every keyframe inserted into one voxel map, as accurate as
    the GICP bounds above."""
    vgicp = run(frames, registration_method="vgicp")
    assert isinstance(vgicp._target, VoxelTarget) and len(vgicp._target) > 1000
    errors = evaluate(vgicp.trajectory(), gt)
    assert errors.ate.rmse < 0.025
    assert errors.rpe_trans.rmse < 0.015
    assert np.degrees(errors.rpe_rot.rmse) < 0.15


def test_gicp_target_rebuilt_every_few_keyframes(frames, gt):
    """slam.target_rebuild_keyframes 3: the GICP target is rebuilt at every third keyframe (or
    when the local map moved), every keyframe still joins the local map, the GICP bounds hold."""

    class Watched(Odometry):
        def _update_map(self) -> None:
            before, points = self._target, len(self._local)
            super()._update_map()
            self.rebuilt.append(self._target is not before)
            self.grew.append(len(self._local) != points)

    cfg = Config()
    cfg.slam.target_rebuild_keyframes = 3
    frame_list, T_imu_lidar = frames
    odometry = Watched(cfg.slam, T_imu_lidar)
    odometry.rebuilt, odometry.grew = [], []
    for frame in frame_list:
        odometry.process(frame)
    rebuilt = odometry.rebuilt
    assert rebuilt[0] and all(odometry.grew)
    assert len(rebuilt) / 3 <= sum(rebuilt) < len(rebuilt), rebuilt
    errors = evaluate(odometry.trajectory(), gt)
    assert errors.ate.rmse < 0.025
    assert errors.rpe_trans.rmse < 0.015
    assert np.degrees(errors.rpe_rot.rmse) < 0.15


def test_keyframes_hold_the_solved_poses(lio):
    """The bulk refresh after each solve (one read of every pose) keeps every keyframe at the
    graph's pose, as reading them one by one would."""
    assert len(lio.keyframe_list) > 5
    for kf in lio.keyframe_list:
        np.testing.assert_allclose(kf.T_map_lidar, lio.graph.pose_lidar(kf.index), atol=1e-12)


def test_keyframes_follow_distance_angle_and_time(lio):
    kf = lio.keyframes()
    assert 4 <= len(kf) <= 20  # ~8 m travelled at 1 m spacing
    # each keyframe is at least (nearly) 1 m, 0.2 rad or 2 s from the one before
    policy = KeyframePolicy(0.95, 0.19, 1.95)
    pairs = zip(kf.poses[:-1], kf.poses[1:], np.diff(kf.stamps_ns), strict=True)
    assert all(policy.is_keyframe(a, b, int(dt)) for a, b, dt in pairs)
    assert not policy.is_keyframe(kf.poses[0], kf.poses[0], 0)


def test_deskewing_lowers_the_error_where_the_robot_turns_fastest(frames, lio, gt):
    plain = run(frames, deskew=False)
    R = gt.poses[:, :3, :3]
    turn = np.array([np.linalg.norm(_rotvec(R[i].T @ R[i + 1])) for i in range(len(R) - 1)])
    fastest = np.argsort(turn)[-10:]

    def rpe_on_fastest(odometry):
        est, ref = associated_poses(odometry.trajectory(), gt)
        trans, _ = rpe_errors(align(est, ref).apply(est), ref, 1)
        return float(np.sqrt(np.mean(trans[fastest] ** 2)))

    assert rpe_on_fastest(lio) < 0.6 * rpe_on_fastest(plain)


def _rotvec(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def test_pose_at_follows_the_imu_between_sweeps(lio, gt, recording):
    est = lio.trajectory()
    assert np.allclose(lio.pose_at(int(est.stamps_ns[5])), est.poses[5], atol=1e-9)
    with pytest.raises(OdometryError, match="no pose at"):
        lio.pose_at(int(est.stamps_ns[0]) - NS_PER_S)
    # the IMU frame's ground truth at 200 Hz, between the sweep stamps
    imu_gt = read_tum(recording / "ground_truth" / "imu_poses_tum.txt")
    inside = (imu_gt.stamps_ns > est.stamps_ns[0]) & (imu_gt.stamps_ns < est.stamps_ns[-1])
    stamps, gt_imu = imu_gt.stamps_ns[inside], imu_gt.poses[inside]
    est_imu = np.stack([lio.pose_at(int(t)) for t in stamps]) @ np.linalg.inv(lio.T_imu_lidar)
    aligned = align(est_imu, gt_imu).apply(est_imu)
    assert np.sqrt(np.mean(np.sum((aligned[:, :3, 3] - gt_imu[:, :3, 3]) ** 2, axis=1))) < 0.025


def test_loop_closures_enter_the_graph(frames, gt):
    # the recording has no revisit after 30 s; 3 s and 5 m make the overlapping recent keyframes
    # candidates, so verified loops (true ones: the same forest) go through the graph
    odometry = run(frames, loop_min_age_s=3.0, loop_radius_m=5.0)
    assert len(odometry.loop_closures) >= 3
    assert all(loop.inlier_fraction >= 0.5 and loop.j - loop.i >= 2 for loop in odometry.loop_closures)
    assert evaluate(odometry.trajectory(), gt).ate.rmse < 0.025  # 0.011 measured, as without loops


def test_lidar_only_without_imu(frames, gt):
    odometry = run(frames, use_imu=False)
    assert evaluate(odometry.trajectory(), gt).ate.rmse < 0.05


def test_bad_sweeps_and_imu_gaps_keep_the_loop_going(frames, gt):
    frame_list, T_imu_lidar = frames
    damaged = []
    for k, f in enumerate(frame_list):
        sweep, imu = f.sweep, f.imu
        if k == 20:  # NaN points
            xyz = sweep.xyz.copy()
            xyz[::3] = np.nan
            sweep = Sweep(sweep.stamp_ns, xyz, sweep.time, sweep.intensity, sweep.ring, sweep.frame_id)
        if k == 30:  # an empty sweep
            sweep = Sweep(sweep.stamp_ns, np.zeros((0, 3)), np.zeros(0, np.float32))
        if 40 <= k <= 41:  # an IMU gap: no samples at all for two frames
            imu = ImuSamples.empty()
        damaged.append(Frame(sweep, imu))
    odometry = Odometry(Config().slam, T_imu_lidar)
    results = [odometry.process(f) for f in damaged]
    assert not results[30].registered and results[30].num_points == 0
    assert results[20].registered and results[41].registered
    assert evaluate(odometry.trajectory(), gt).ate.rmse < 0.04


def test_prepared_frames_give_the_same_poses_and_a_stale_preparation_is_redone(frames):
    """Preparing a frame ahead (as the reading thread does) changes nothing; a sweep replaced
    after its frame was prepared is prepared again, not registered from the old arrays."""
    frame_list, T_imu_lidar = frames
    ahead, here = Odometry(Config().slam, T_imu_lidar), Odometry(Config().slam, T_imu_lidar)
    for f in frame_list[:4]:
        a, b = ahead.process(ahead.prepare(f)), here.process(f)
        np.testing.assert_array_equal(a.T_map_lidar, b.T_map_lidar)
        assert a.num_source == b.num_source
    f = frame_list[4]
    half = Sweep(f.sweep.stamp_ns, f.sweep.xyz[::2], f.sweep.time[::2], None, None, f.sweep.frame_id)
    stale = dataclasses.replace(ahead.prepare(f), sweep=half)  # prepared for the whole sweep
    assert not stale.prepared.fits(half)
    assert ahead.process(stale).num_points == here.process(Frame(half, f.imu)).num_points < len(f.sweep)


def test_sweeps_out_of_order_are_refused(frames):
    frame_list, T_imu_lidar = frames
    odometry = Odometry(Config().slam, T_imu_lidar)
    odometry.process(frame_list[1])
    with pytest.raises(OdometryError, match="not after the previous"):
        odometry.process(frame_list[0])


# ---------------------------------------------------------------------------------------
# pieces, on synthetic data


def forest(seed: int = 0) -> np.ndarray:
    """Map-frame points: rough ground and 40 vertical trunks within 25 m."""
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(-25, 25, (6000, 2)), rng.normal(0, 0.02, 6000)]
    ground[:, 2] += 0.3 * np.sin(ground[:, 0] / 4.0) * np.cos(ground[:, 1] / 5.0)
    trunks = []
    for cx, cy in rng.uniform(-20, 20, (40, 2)):
        a, z = rng.uniform(0, 2 * np.pi, 150), rng.uniform(0, 4, 150)
        trunks.append(np.c_[cx + 0.3 * np.cos(a), cy + 0.3 * np.sin(a), z])
    return np.concatenate([ground, *trunks])


def pose(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = [x, y, 0.5]
    return T


def keyframe(
    index: int, stamp_s: float, T_true: np.ndarray, T_est: np.ndarray, world: np.ndarray
) -> Keyframe:
    points = transform_points(np.linalg.inv(T_true), world).astype(np.float32)
    return Keyframe(index, int(stamp_s * NS_PER_S), T_est, points)


def test_loop_closure_recovers_the_drift_of_a_revisit():
    world = forest()
    keyframes = Keyframes()
    keyframes.append(keyframe(0, 0.0, pose(0, 0, 0), pose(0, 0, 0), world))
    keyframes.append(keyframe(1, 20.0, pose(10, 0, 1.0), pose(10, 0, 1.0), world))
    # back near the start after 60 s, with 0.4 m and 2 degrees of drift in the estimate
    T_true = pose(1.0, 0.5, 0.3)
    keyframes.append(keyframe(2, 60.0, T_true, T_true @ pose(0.4, -0.2, np.radians(2)), world))
    detector = LoopDetector(RegistrationSettings(), radius_m=5.0, min_age_s=30.0, min_inlier_fraction=0.5)
    assert detector.candidates(keyframes, 2) == [0]
    loop = detector.detect(keyframes, 2)
    assert loop is not None and (loop.i, loop.j) == (0, 2)
    T_expected = np.linalg.inv(pose(0, 0, 0)) @ T_true
    assert np.linalg.norm(loop.T_i_j[:3, 3] - T_expected[:3, 3]) < 0.03
    assert loop.inlier_fraction > 0.9


@pytest.mark.parametrize("method", ["gicp", "vgicp"])
def test_loop_closure_rejects_a_wrong_place_and_a_recent_keyframe(method):
    keyframes = Keyframes()
    keyframes.append(keyframe(0, 0.0, pose(0, 0, 0), pose(0, 0, 0), forest(1)))
    keyframes.append(keyframe(1, 60.0, pose(0, 0, 0), pose(0.5, 0, 0), forest(2)))  # another forest
    settings = RegistrationSettings(method=method)  # loops register with GICP either way
    detector = LoopDetector(settings, radius_m=5.0, min_age_s=30.0, min_inlier_fraction=0.5)
    assert detector.detect(keyframes, 1) is None
    young = LoopDetector(RegistrationSettings(), radius_m=5.0, min_age_s=90.0, min_inlier_fraction=0.5)
    assert young.candidates(keyframes, 1) == []


def test_a_rebuild_takes_the_newest_keyframes_of_each_cell_however_often_it_was_driven():
    keyframes = Keyframes()
    points = np.zeros((1, 3), np.float32)
    # ten passes over the same 4 m of track (positions 0.5 and 1.5 m share the first 2 m cell)
    for k in range(40):
        x = 0.5 + (k % 4)
        keyframes.append(Keyframe(k, k * NS_PER_S, pose(x, 0.1, 0.0), points))
    everything = keyframes.within(np.array([2.0, 0.0, 0.0]), 50.0)
    assert len(everything) == 40  # the history: grows with every pass
    thinned = keyframes.newest_per_cell(everything, 2.0, 3)
    assert thinned == [33, 35, 36, 37, 38, 39]  # two cells, the newest three each, oldest first
    assert keyframes.newest_per_cell(everything, 0.0, 3) == list(range(40))  # 0: all, as before
    assert keyframes.newest_per_cell([], 2.0, 3) == []


def test_a_rebuild_reinserts_a_cached_keyframe_cloud_as_if_estimated_anew():
    T = pose(1.0, 0.0, 0.2)
    points = transform_points(np.linalg.inv(T), forest())
    settings = RegistrationSettings(method="vgicp")
    fresh = VoxelTarget(settings, horizon=5)
    fresh.insert(points, T)
    cache = CloudCache(2)
    VoxelTarget(settings, 5, cache=cache).insert(points, pose(0, 0, 0), key=7)  # first seen elsewhere
    assert len(cache) == 1
    rebuilt = VoxelTarget(settings, 5, cache=cache)
    rebuilt.insert(np.zeros((0, 3)), T, key=7)  # the cache's cloud and covariances, at the new pose
    np.testing.assert_allclose(rebuilt.xyz, fresh.xyz, atol=1e-9)
    assert len(rebuilt) == len(fresh) > 100
    for key in (8, 9):
        cache.put(key, cache.get(7))
    assert len(cache) == 2 and cache.get(7) is None  # bounded: the oldest goes


def test_voxel_map_keeps_one_centroid_per_voxel():
    grid = VoxelMap(1.0)
    grid.add(np.array([[0.1, 0.1, 0.1], [0.3, 0.5, 0.9], [np.nan, 0, 0]]))
    grid.add(np.array([[0.2, 0.3, 0.2], [5.5, 5.5, 5.5]]))
    points = grid.points[np.argsort(grid.points[:, 0])]
    assert len(grid) == 2
    assert np.allclose(points[0], [0.2, 0.3, 0.4]) and np.allclose(points[1], [5.5, 5.5, 5.5])


def test_a_source_cap_registers_an_even_subset_and_still_tracks(frames, gt):
    """slam.source_max_points: each sweep registers at most that many of its one-per-voxel
    points, spread over the whole sweep (an even subset in bag order), and the trajectory holds."""
    cap = 1500
    frame_list, T_imu_lidar = frames
    capped, full = Odometry(Config().slam, T_imu_lidar), Odometry(Config().slam, T_imu_lidar)
    capped.slam.source_max_points = cap

    def step(odometry: Odometry, frame: Frame) -> int:
        """Odometry.process, keeping the registered point count."""
        predicted = odometry.predict(frame)
        estimate = odometry.register(predicted)
        if estimate.solve:
            odometry.graph.update()
        odometry.commit(estimate)
        return len(predicted.source)

    counts = [(step(capped, frame), step(full, frame)) for frame in frame_list]
    assert all(n == min(cap, m) for n, m in counts) and any(m > cap for _, m in counts)
    errors = evaluate(capped.trajectory(), gt)
    assert errors.ate.rmse < 0.025
