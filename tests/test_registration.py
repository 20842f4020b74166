"""Registration on a real scan pair, its Hessian-based information, the adaptive threshold,
and the local map."""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
import pytest
import small_gicp

from rugslam._open3d import o3d
from rugslam.geometry import first_per_voxel, one_per_voxel, transform_points, voxel_keys
from rugslam.slam.localmap import LocalMap
from rugslam.slam.registration import (
    AdaptiveThreshold,
    RegistrationError,
    RegistrationSettings,
    Target,
    information_from_hessian,
    model_deviation,
    register,
)
from rugslam.slam.voxel_target import VoxelTarget


@pytest.fixture(scope="module")
def scan_pair(shared_data):
    folder = shared_data / "registration"
    source = np.asarray(o3d.io.read_point_cloud(str(folder / "source.ply")).points)
    target = np.asarray(o3d.io.read_point_cloud(str(folder / "target.ply")).points)
    return source, target, np.loadtxt(folder / "T_target_source.txt")


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(m, deg) of the error pose T_true^-1 T_est."""
    E = np.linalg.inv(T_true) @ T_est
    return float(np.linalg.norm(E[:3, 3])), math.degrees(
        np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(E[:3, :3])))
    )


@pytest.mark.parametrize("method", ["gicp", "vgicp"])
def test_real_scan_pair_recovers_the_true_transform(scan_pair, method):
    """From the identity (truth: 0.5 m, 0.8 deg away) to within 2 cm and 0.2 deg.

    The scan is indoors (median range 3.8 m), so the voxel is 0.15 m, about 1/25 of it.
    """
    source, target, T_true = scan_pair
    settings = RegistrationSettings(method=method, voxel_m=0.15, vgicp_voxel_m=0.45)
    result = register(source, Target(target, settings), np.eye(4), max_correspondence_m=1.0)
    trans_m, rot_deg = _pose_error(result.T_target_source, T_true)
    assert result.converged
    assert trans_m < 0.02 and rot_deg < 0.2, (trans_m, rot_deg)
    assert result.inlier_fraction > 0.7


def test_small_gicp_tangent_order_is_gtsam_pose3s(scan_pair):
    """small_gicp's gradient is the gradient of its cost under gtsam's right perturbation
    T * Pose3.Expmap([omega, v]): rotation first, then translation, in the body frame.

    The target is turned by 1 rad so that a left (world-frame) perturbation would differ."""
    source, target, T_true = scan_pair
    turn = np.eye(4)
    turn[:3, :3] = gtsam.Rot3.Ypr(1.0, 0.3, -0.2).matrix()
    settings = RegistrationSettings(voxel_m=0.25)
    src, tgt = Target(source, settings), Target(target @ turn[:3, :3].T, settings)
    factor, rejector = small_gicp.GICPFactor(), small_gicp.DistanceRejector()
    T = turn @ T_true
    T[:3, 3] += [0.05, -0.03, 0.02]  # off the optimum so the gradient is not ~0

    def cost(pose: np.ndarray) -> tuple[np.ndarray, float]:
        b, e = np.zeros(6), 0.0
        for i in range(0, len(src), 50):
            ok, _, bi, ei = factor.linearize(tgt.cloud, src.cloud, tgt.tree, pose, i, rejector)
            if ok:
                b, e = b + bi.ravel(), e + ei
        return b, e

    def numeric_gradient(side: str, step: float = 1e-6) -> np.ndarray:
        grad = np.zeros(6)
        for k in range(6):
            d = np.zeros(6)
            d[k] = step
            plus, minus = gtsam.Pose3.Expmap(d), gtsam.Pose3.Expmap(-d)
            if side == "right":
                pair = (gtsam.Pose3(T) * plus, gtsam.Pose3(T) * minus)
            else:
                pair = (plus * gtsam.Pose3(T), minus * gtsam.Pose3(T))
            grad[k] = (cost(pair[0].matrix())[1] - cost(pair[1].matrix())[1]) / (2 * step)
        return grad

    analytic = cost(T)[0]
    right, left = numeric_gradient("right"), numeric_gradient("left")
    np.testing.assert_allclose(analytic[3:], right[3:], rtol=1e-3)
    # rotation: close, not exact (small_gicp holds R C R^T fixed while linearising)
    assert np.linalg.norm(analytic[:3] - right[:3]) < 0.1 * np.linalg.norm(right[:3])
    assert np.linalg.norm(analytic - left) > 0.5 * np.linalg.norm(left)


def test_information_follows_the_scene_geometry():
    """On a flat floor the Hessian constrains z, roll and pitch far more than x, y and yaw.

    Source and target are independent samples of the floor, so nothing but the plane ties
    them; the floor on the covariance is set negligible to see the Hessian itself.
    """
    rng = np.random.default_rng(0)

    def floor(n: int) -> np.ndarray:
        return np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.normal(0, 0.005, n)])

    settings = RegistrationSettings(voxel_m=0.3, min_sigma_m=1e-9, min_sigma_rad=1e-9)
    result = register(
        floor(20000) + [0.0, 0.0, 0.05], Target(floor(20000), settings), max_correspondence_m=1.0
    )
    assert abs(result.T_target_source[2, 3] + 0.05) < 0.005
    info = result.information
    assert np.allclose(info, info.T, rtol=1e-9, atol=1e-6 * np.abs(info).max())
    assert info[5, 5] > 100 * max(info[3, 3], info[4, 4])  # z vs x, y
    assert min(info[0, 0], info[1, 1]) > 100 * info[2, 2]  # roll, pitch vs yaw


def test_information_from_hessian_limits():
    H = np.diag([4.0, 4.0, 4.0, 1.0, 1.0, 1.0]) * 1e3
    # weak H: covariance ~ s^2 H^-1 (s^2 = 2 e / (n - 6) = 1)
    info = information_from_hessian(H, error=47.0, num_inliers=100, min_sigma_rad=1e-6, min_sigma_m=1e-6)
    np.testing.assert_allclose(info, H, rtol=1e-6)
    # strong H: covariance ~ the floor
    info = information_from_hessian(H * 1e9, 47.0, 100, min_sigma_rad=0.002, min_sigma_m=0.01)
    np.testing.assert_allclose(np.diag(info), [0.002**-2] * 3 + [0.01**-2] * 3, rtol=1e-3)
    # singular H: finite, zero along the unconstrained axis
    H0 = H.copy()
    H0[3, 3] = 0.0
    info = information_from_hessian(H0, 47.0, 100, 0.002, 0.01)
    assert np.all(np.isfinite(info)) and abs(info[3, 3]) < 1e-9


def test_model_deviation_and_adaptive_threshold():
    r_max = 100.0
    turn = np.eye(4)
    turn[:3, :3] = gtsam.Rot3.Yaw(0.01).matrix()
    assert model_deviation(turn, r_max) == pytest.approx(2 * r_max * math.sin(0.005))
    threshold = AdaptiveThreshold(initial_m=2.0, min_motion_m=0.1, max_range_m=r_max)
    assert threshold.value_m == 2.0
    shift = np.eye(4)
    shift[0, 3] = 0.05  # below min motion: ignored
    threshold.update(np.eye(4), shift)
    assert threshold.value_m == 2.0
    for dx in (0.3, 0.4):
        shift[0, 3] = dx
        threshold.update(np.eye(4), shift)
    assert threshold.value_m == pytest.approx(3 * math.sqrt((0.3**2 + 0.4**2) / 2))


def test_too_few_points_is_a_clear_error():
    with pytest.raises(RegistrationError, match="too few points"):
        Target(np.zeros((3, 3)), RegistrationSettings())


def test_local_map_caps_voxels_and_crops_to_radius():
    local = LocalMap(voxel_m=1.0, max_points_per_voxel=3, radius_m=10.0)
    cluster = np.full((5, 3), 0.5) + np.arange(5)[:, None] * 0.01  # five points in one voxel
    local.add(cluster, np.zeros(3))
    assert len(local) == 3
    np.testing.assert_array_equal(local.points, cluster[:3])  # the first ones stay
    local.add(np.array([[0.7, 0.7, 0.7], [20.0, 0.0, 0.0], [5.5, 0.0, 0.0]]), np.zeros(3))
    assert len(local) == 4  # full voxel refuses, far point is dropped, the 5.5 m one joins
    local.add(np.zeros((0, 3)), np.array([14.0, 0.0, 0.0]))  # the robot moves on
    np.testing.assert_array_equal(local.points, [[5.5, 0.0, 0.0]])


def test_local_map_insertion_equals_merging_and_capping_anew():
    """Incremental insertion gives the same points, in the same order, as capping the whole
    merged map again at every insertion (the older way)."""
    rng = np.random.default_rng(7)
    local = LocalMap(voxel_m=0.5, max_points_per_voxel=4, radius_m=12.0)
    reference = np.zeros((0, 3))
    for step in range(6):
        robot = np.array([2.0 * step, 0.0, 0.0])
        new = np.concatenate([rng.uniform(-8, 8, (3000, 3)) + robot, np.repeat(robot[None] + 1.1, 30, 0)])
        local.add(new, robot)
        merged = np.concatenate([reference, new])
        merged = merged[first_per_voxel(voxel_keys(merged, 0.5), 4)]
        reference = merged[np.sum((merged - robot) ** 2, axis=1) <= 12.0**2]
        np.testing.assert_array_equal(local.points, reference)
    assert 0 < len(local) < 6 * 3030


def test_voxel_target_estimates_covariances_with_the_previous_keyframes():
    """vgicp_context_keyframes 1: a keyframe goes in together with the one before it (its
    covariances estimated on both), which is what inserting the union by hand gives."""
    settings = RegistrationSettings(method="vgicp", voxel_m=0.25, vgicp_voxel_m=0.5)
    moved = np.eye(4)
    moved[:3, 3] = [0.3, -0.2, 0.0]
    first, second = _yard(0), _yard(1)
    with_context = VoxelTarget(settings, horizon=5, context=1)
    with_context.insert(first, np.eye(4))
    with_context.insert(second, moved)
    by_hand = VoxelTarget(settings, horizon=5)
    by_hand.insert(first, np.eye(4))
    by_hand.insert(np.concatenate([transform_points(moved, second), first]), np.eye(4))
    order_a, order_b = np.lexsort(with_context.xyz.T), np.lexsort(by_hand.xyz.T)
    np.testing.assert_allclose(with_context.xyz[order_a], by_hand.xyz[order_b], atol=1e-9)
    alone = VoxelTarget(settings, horizon=5)
    alone.insert(first, np.eye(4))
    alone.insert(second, moved)
    assert len(alone) == len(with_context)  # the same voxels, weighted otherwise
    assert not np.allclose(alone.xyz[np.lexsort(alone.xyz.T)], with_context.xyz[order_a], atol=1e-6)


def test_one_per_voxel_keeps_the_first_point_of_each_voxel():
    """The unstable-sort downsampling keeps exactly the points the stable-sort version keeps."""
    rng = np.random.default_rng(3)
    points = np.concatenate([rng.uniform(-30, 30, (20000, 3)), np.repeat(rng.uniform(-5, 5, (50, 3)), 40, 0)])
    points = points[rng.permutation(len(points))]
    for voxel_m in (0.2, 0.5, 2.0):
        fast = one_per_voxel(points, voxel_m)
        np.testing.assert_array_equal(fast, first_per_voxel(voxel_keys(points, voxel_m), 1))
        assert 0 < fast.sum() < len(points)
    assert one_per_voxel(np.zeros((0, 3)), 0.5).shape == (0,)


def _yard(seed: int) -> np.ndarray:
    """Three walls and a floor with boxes, (N, 3) m in the frame of a lidar 1.2 m above it
    (the planes off the voxel boundaries: a surface on one is split between two voxels)."""
    rng = np.random.default_rng(seed)
    t, z = rng.uniform(-1, 1, 9000), rng.uniform(-1, 3, 9000)
    walls = [
        np.c_[15 * t[:3000], np.full(3000, 12.1), z[:3000]],
        np.c_[np.full(3000, 15.1), 12 * t[3000:6000], z[3000:6000]],
        np.c_[np.full(3000, -9.1), 12 * t[6000:], z[6000:]],
    ]
    floor = np.c_[rng.uniform(-9, 15, 8000), rng.uniform(-12, 12, 8000), np.full(8000, -1.2)]
    boxes = [rng.uniform(-0.6, 0.6, (1500, 3)) + c for c in ([4, 3, 0], [-3, -6, 0.5], [9, -4, 0])]
    cloud = np.concatenate([*walls, floor, *boxes])
    return cloud[one_per_voxel(cloud, 0.25)]


def test_voxel_target_registers_grows_by_insertion_and_forgets_by_recency():
    settings = RegistrationSettings(method="vgicp", voxel_m=0.25, vgicp_voxel_m=0.5)
    target = VoxelTarget(settings, horizon=2)
    target.insert(_yard(0), np.eye(4))
    first = len(target)
    assert first > 1000 and target.xyz.shape == (first, 3) and target.tree is not None
    # a second sweep of the same place from 0.4 m / 3 deg away registers to the voxel map
    c, s = math.cos(math.radians(3.0)), math.sin(math.radians(3.0))
    truth = np.array([[c, -s, 0, 0.4], [s, c, 0, -0.2], [0, 0, 1, 0.05], [0, 0, 0, 1.0]])
    source = transform_points(np.linalg.inv(truth), _yard(1))
    result = register(Target(source, replace(settings, method="gicp", voxel_m=0.5)), target, np.eye(4), 1.0)
    trans_m, rot_deg = _pose_error(result.T_target_source, truth)
    assert trans_m < 0.03 and rot_deg < 0.2, (trans_m, rot_deg)
    # the same place again adds no voxels; a place 200 m away does, and after `horizon`
    # insertions without a point the first place's voxels are gone
    target.insert(source, truth)
    assert len(target) < 1.1 * first
    far = np.eye(4)
    far[0, 3] = 200.0
    target.insert(_yard(2), far)
    target.insert(_yard(3), far)
    assert len(target) < 1.1 * first and np.all(target.xyz[:, 0] > 150.0)
    with pytest.raises(RegistrationError, match="vgicp"):
        VoxelTarget(RegistrationSettings(method="gicp"), horizon=2)
