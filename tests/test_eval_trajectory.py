"""Pose files and trajectory metrics, against published reference values (evo's test data)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rugslam.cli import main
from rugslam.eval.trajectory import (
    Alignment,
    TrajectoryEvalError,
    associate,
    evaluate,
    rpe_errors,
    umeyama,
)
from rugslam.io.poses import PoseFileError, read_kitti, read_poses, read_tum, write_kitti, write_tum
from rugslam.types import Trajectory


@pytest.fixture(scope="module")
def traj_dir(shared_data):
    return shared_data / "trajectories"


@pytest.fixture(scope="module")
def kitti_gt(traj_dir):
    return read_kitti(traj_dir / "KITTI_00_gt.txt")


@pytest.mark.parametrize("name, reference_m", [("ORB", 1.3034497), ("SPTAM", 3.7384879)])
def test_kitti_00_ate_matches_reference(traj_dir, kitti_gt, name, reference_m):
    est = read_kitti(traj_dir / f"KITTI_00_{name}.txt")
    errors = evaluate(est, kitti_gt, by="index", alignment="se3")
    assert errors.pairs == 4541
    assert errors.ate.rmse == pytest.approx(reference_m, abs=5e-7)


def test_fr1_xyz_ate_matches_reference(traj_dir):
    est = read_tum(traj_dir / "freiburg1_xyz-rgbdslam.txt")
    gt = read_tum(traj_dir / "freiburg1_xyz-groundtruth.txt")
    errors = evaluate(est, gt, by="time", max_diff_s=0.02, alignment="se3")
    assert errors.pairs == 786
    assert errors.ate.rmse == pytest.approx(0.013473, abs=5e-7)


def _random_trajectory(rng: np.random.Generator, n: int = 60) -> Trajectory:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.5, (n, 3))).as_matrix()
    poses[:, :3, 3] = np.cumsum(rng.normal(0, 1.0, (n, 3)), axis=0)
    return Trajectory(np.arange(n, dtype=np.int64) * 100_000_000 + 1_600_000_000_000_000_000, poses)


@pytest.mark.parametrize("with_scale", [False, True])
def test_umeyama_recovers_a_known_similarity(with_scale):
    rng = np.random.default_rng(3)
    source = rng.normal(0, 5, (50, 3))
    R = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    t = np.array([4.0, -2.0, 7.5])
    scale = 2.5 if with_scale else 1.0
    found = umeyama(source, scale * source @ R.T + t, with_scale=with_scale)
    np.testing.assert_allclose(found.R, R, atol=1e-12)
    np.testing.assert_allclose(found.t, t, atol=1e-10)
    assert found.scale == pytest.approx(scale, rel=1e-12)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(4)
    source = rng.normal(0, 1, (20, 3))
    mirrored = source * np.array([1.0, 1.0, -1.0])  # best orthogonal fit is a reflection
    found = umeyama(source, mirrored)
    assert np.linalg.det(found.R) == pytest.approx(1.0)


def test_sim3_alignment_removes_scale_drift_and_rpe_is_alignment_free():
    rng = np.random.default_rng(5)
    gt = _random_trajectory(rng)
    moved = Alignment(Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix(), np.array([1.0, 2.0, 3.0]), 0.5)
    est = Trajectory(gt.stamps_ns.copy(), moved.apply(gt.poses))
    assert evaluate(est, gt, alignment="sim3").ate.rmse < 1e-9
    assert evaluate(est, gt, alignment="se3").ate.rmse > 0.1  # scale is not removable by SE(3)
    rigid = Trajectory(gt.stamps_ns.copy(), Alignment(moved.R, moved.t).apply(gt.poses))
    errors = evaluate(rigid, gt, alignment="none")
    assert errors.ate.rmse > 1.0 and errors.rpe_trans.max < 1e-9 and errors.rpe_rot.max < 1e-9


def test_rpe_of_a_known_drift():
    """A straight 1 m/frame path whose estimate overshoots by 1 cm/frame: RPE/1 frame = 1 cm, 0 rad."""
    n = 30
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = np.arange(n)
    est = gt.copy()
    est[:, 0, 3] *= 1.01
    trans, rot = rpe_errors(est, gt, 1, "frames")
    np.testing.assert_allclose(trans, 0.01, atol=1e-12)
    np.testing.assert_allclose(rot, 0.0, atol=1e-12)
    trans_5m, _ = rpe_errors(est, gt, 5, "m")
    assert len(trans_5m) == n - 5
    np.testing.assert_allclose(trans_5m, 0.05, atol=1e-12)


def test_association_is_greedy_smallest_difference_first():
    a = np.array([100, 200, 300], dtype=np.int64)
    b = np.array([105, 195, 120, 900], dtype=np.int64)
    ia, ib = associate(a, b, max_diff_s=50e-9)
    # 100 pairs with 105 (diff 5), 200 with 195 (diff 5); 300 has nothing within 50 ns; 120 loses to 105
    assert ia.tolist() == [0, 1] and ib.tolist() == [0, 1]


def test_tum_and_kitti_round_trip(tmp_path):
    traj = _random_trajectory(np.random.default_rng(6), 20)
    write_tum(tmp_path / "p.txt", traj)
    back = read_tum(tmp_path / "p.txt")
    np.testing.assert_array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-8)
    write_kitti(tmp_path / "k.txt", traj)
    back = read_kitti(tmp_path / "k.txt")
    np.testing.assert_array_equal(back.stamps_ns, np.arange(20))
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-8)


@pytest.mark.parametrize(
    "text, fmt, message",
    [
        ("1 2 3\n", "tum", "expected 8 numbers"),
        ("0 0 0 0 0 0 0 0\n", "tum", "zero-length quaternion"),
        ("1 2 3 4 5 6 7 8 9 10 11 x\n", "kitti", "not a number"),
        ("# only a comment\n", "kitti", "no poses"),
        ("0 0 0 0 0 0 0 1\n", "csv", "unknown pose format"),
    ],
)
def test_bad_pose_files_are_one_clear_error(tmp_path, text, fmt, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(PoseFileError, match=message):
        read_poses(path, fmt)


def test_disjoint_clocks_are_refused():
    traj = _random_trajectory(np.random.default_rng(7), 10)
    later = Trajectory(traj.stamps_ns + 10**12, traj.poses)
    with pytest.raises(TrajectoryEvalError, match="same clock"):
        evaluate(later, traj)


def test_cli_eval_traj_prints_the_reference_ate(traj_dir, capsys):
    code = main(
        [
            "eval",
            "traj",
            str(traj_dir / "freiburg1_xyz-rgbdslam.txt"),
            str(traj_dir / "freiburg1_xyz-groundtruth.txt"),
            "--max-diff",
            "0.02",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "786" in out and "0.013473" in out


def test_cli_eval_traj_kitti_length_mismatch_is_an_error(tmp_path, traj_dir, capsys):
    short = tmp_path / "short.txt"
    short.write_text("".join((traj_dir / "KITTI_00_ORB.txt").read_text().splitlines(keepends=True)[:10]))
    code = main(["eval", "traj", str(short), str(traj_dir / "KITTI_00_gt.txt"), "--format", "kitti"])
    assert code == 2
    assert "differ in length" in capsys.readouterr().err


def test_tum_stamps_round_trip_to_the_nanosecond(tmp_path):
    import numpy as np

    from rugslam.io.poses import read_tum, write_tum
    from rugslam.types import Trajectory

    stamps = np.array([1_700_000_000_005_000_000, 1_700_000_000_104_999_999, 3], dtype=np.int64)
    traj = Trajectory(stamps, np.tile(np.eye(4), (3, 1, 1)))
    write_tum(tmp_path / "t.txt", traj)
    assert "1700000000.005000000 " in (tmp_path / "t.txt").read_text()
    assert np.array_equal(read_tum(tmp_path / "t.txt").stamps_ns, stamps)
