"""The iSAM2 wrapper (QR fall-back on loose priors) and lidar between factors."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from rugslam.factors.isam import GraphError, Isam, X
from rugslam.factors.lidar import FactorError, between_factor, pose_prior


def _pose(yaw: float, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Yaw(yaw).matrix()
    T[:3, 3] = xyz
    return T


def _loose_heading_problem(isam: Isam) -> np.ndarray:
    """A prior that knows roll, pitch and z but not heading or x, y (sigma 1e4) before tight
    odometry: Cholesky squares that 1e8 spread of scales and gives up."""
    isam.add(pose_prior(0, np.eye(4), np.array([1e-3, 1e-3, 1e4]), np.array([1e4, 1e4, 1e-3])))
    T01 = _pose(0.1, [1.0, 0.0, 0.0])
    info = np.diag([1e8] * 6)
    isam.add(between_factor(0, 1, T01, info))
    isam.insert(X(0), gtsam.Pose3())
    isam.insert(X(1), gtsam.Pose3())
    return T01


def test_plain_cholesky_fails_on_a_loose_prior():
    params = gtsam.ISAM2Params()
    raw = gtsam.ISAM2(params)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(pose_prior(0, np.eye(4), np.array([1e-3, 1e-3, 1e4]), np.array([1e4, 1e4, 1e-3])))
    graph.add(between_factor(0, 1, _pose(0.1, [1, 0, 0]), np.diag([1e8] * 6)))
    values.insert(X(0), gtsam.Pose3())
    values.insert(X(1), gtsam.Pose3())
    with pytest.raises(RuntimeError, match="Indeterminate"):
        raw.update(graph, values)


def test_wrapper_falls_back_to_qr_and_solves_it():
    isam = Isam(factorization="CHOLESKY")
    T01 = _loose_heading_problem(isam)
    isam.update()
    assert isam.factorization == "QR"
    np.testing.assert_allclose(np.linalg.inv(isam.pose(0)) @ isam.pose(1), T01, atol=1e-6)
    # later updates keep working on QR, with the factors from before the switch
    isam.add(between_factor(1, 2, T01, np.diag([1e8] * 6)))
    isam.insert(X(2), gtsam.Pose3(isam.pose(1)))
    isam.update()
    np.testing.assert_allclose(np.linalg.inv(isam.pose(0)) @ isam.pose(2), T01 @ T01, atol=1e-6)
    assert isam.num_factors == 3


def test_under_constrained_graph_is_one_clear_error():
    isam = Isam()
    isam.add(between_factor(0, 1, np.eye(4), np.eye(6)))
    isam.insert(X(0), gtsam.Pose3())
    isam.insert(X(1), gtsam.Pose3())
    with pytest.raises(GraphError, match="under-constrained near variable x"):
        isam.update()


def test_lidar_factor_weights_follow_the_information():
    """Two conflicting measurements of X(1): the result sits where their information weighs it,
    per axis (x trusts the first, y the second) - the information is used, not a constant."""
    isam = Isam()
    isam.add(pose_prior(0, np.eye(4), np.array([1e-6] * 3), np.array([1e-6] * 3)))
    info_a = np.diag([1e4, 1e4, 1e4, 1e4, 1.0, 1e4])  # x sure, y loose
    info_b = np.diag([1e4, 1e4, 1e4, 1.0, 1e4, 1e4])  # y sure, x loose
    isam.add(between_factor(0, 1, _pose(0.0, [1.0, 0.0, 0.0]), info_a))
    isam.add(between_factor(0, 1, _pose(0.0, [0.0, 1.0, 0.0]), info_b))
    isam.insert(X(0), gtsam.Pose3())
    isam.insert(X(1), gtsam.Pose3())
    isam.update(extra_iterations=2)
    np.testing.assert_allclose(isam.pose(1)[:3, 3], [1e4 / (1e4 + 1), 1e4 / (1e4 + 1), 0.0], atol=1e-6)
    cov = isam.marginal_covariance(X(1))
    assert cov[3, 3] < 2e-4 and cov[4, 4] < 2e-4  # each axis as sure as its surer measurement


def test_bad_information_is_refused():
    with pytest.raises(FactorError, match="positive definite"):
        between_factor(0, 1, np.eye(4), np.zeros((6, 6)))
    with pytest.raises(FactorError, match="6x6"):
        between_factor(0, 1, np.eye(4), np.eye(3))
