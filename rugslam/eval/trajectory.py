"""Trajectory accuracy: absolute trajectory error (ATE) and relative pose error (RPE).

Definitions follow the TUM RGB-D benchmark (Sturm et al., IROS 2012):

- Association: every (estimate, ground truth) stamp pair closer than ``max_diff_s`` is a
  candidate; candidates are taken greedily from the smallest time difference up, each stamp
  used at most once.
- ATE: the estimate's positions are aligned to the ground truth's by least squares, then the
  error is the distance between each aligned estimated position and its ground truth.
  The alignment is Umeyama's closed form (IEEE PAMI 13(4), 1991): rotation and translation
  (SE(3)), optionally with scale (Sim(3)), or none.
- RPE: over a step of ``delta`` frames (or the first frame at least ``delta`` metres further
  along the ground truth's path), the error pose is ``E_i = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``
  with Q the ground truth and P the estimate; its translation norm (m) and rotation angle (rad)
  are reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rugslam.errors import RugslamError
from rugslam.types import NS_PER_S, Trajectory

ALIGNMENTS = ("se3", "sim3", "none")
#: s, largest stamp difference of a pair: 11 days, far beyond any use, within int64 nanoseconds
MAX_DIFF_LIMIT_S = 1e6
DELTA_UNITS = ("frames", "m")


class TrajectoryEvalError(RugslamError):
    """Two trajectories cannot be compared as asked."""


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a set of non-negative errors (same unit as the errors)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    count: int

    @staticmethod
    def of(errors: np.ndarray) -> ErrorStats:
        errors = np.asarray(errors, dtype=np.float64)
        if errors.size == 0:
            raise TrajectoryEvalError("no errors to summarise (too few poses for this delta?)")
        return ErrorStats(
            rmse=float(np.sqrt(np.mean(errors**2))),
            mean=float(np.mean(errors)),
            median=float(np.median(errors)),
            std=float(np.std(errors)),
            min=float(np.min(errors)),
            max=float(np.max(errors)),
            count=int(errors.size),
        )


@dataclass(frozen=True)
class Alignment:
    """The similarity ``x -> scale * R @ x + t`` that maps the estimate onto the ground truth."""

    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,) metres
    scale: float = 1.0

    @property
    def T(self) -> np.ndarray:
        """4x4 form (the scale multiplies the rotation block)."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    def apply(self, poses: np.ndarray) -> np.ndarray:
        """Aligned copies of (N, 4, 4) poses: rotated, translated, positions scaled."""
        out = poses.copy()
        out[:, :3, :3] = self.R @ poses[:, :3, :3]
        out[:, :3, 3] = self.scale * poses[:, :3, 3] @ self.R.T + self.t
        return out


@dataclass(frozen=True)
class TrajectoryErrors:
    """ATE and RPE of one estimate against its ground truth."""

    pairs: int  # associated poses
    alignment: Alignment
    ate: ErrorStats  # metres
    rpe_trans: ErrorStats  # metres
    rpe_rot: ErrorStats  # radians
    delta: float
    delta_unit: str

    def format(self) -> str:
        """A short human-readable table."""
        unit = "frames" if self.delta_unit == "frames" else "m"
        lines = [
            f"{'pairs':<18} {self.pairs}",
            f"{'alignment scale':<18} {self.alignment.scale:.6f}",
            f"{'':<18} {'rmse':<11} {'mean':<11} {'median':<11} max",
            _row("ATE (m)", self.ate),
            _row(f"RPE/{self.delta:g}{unit} (m)", self.rpe_trans),
            _row(f"RPE/{self.delta:g}{unit} (deg)", self.rpe_rot, np.degrees(1.0)),
        ]
        return "\n".join(lines)


def _row(name: str, s: ErrorStats, k: float = 1.0) -> str:
    return f"{name:<18} {s.rmse * k:<11.6f} {s.mean * k:<11.6f} {s.median * k:<11.6f} {s.max * k:.6f}"


# ---------------------------------------------------------------------------------------
# association


def associate(
    stamps_a_ns: np.ndarray, stamps_b_ns: np.ndarray, max_diff_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of stamp pairs closer than ``max_diff_s``, each stamp used once.

    Greedy from the smallest |a - b| up, as the TUM benchmark's ``associate.py``; the result is
    ordered by ``a``'s stamps.
    """
    a = np.asarray(stamps_a_ns, dtype=np.int64)
    b = np.asarray(stamps_b_ns, dtype=np.int64)
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    max_diff_ns = int(round(max_diff_s * NS_PER_S))
    lo = np.searchsorted(b_sorted, a - max_diff_ns, side="left")
    hi = np.searchsorted(b_sorted, a + max_diff_ns, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(len(a)), counts)
    # position within each a's window of candidates, then into b_sorted
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    jb = lo[ia] + offsets
    diff = np.abs(a[ia] - b_sorted[jb])
    keep = diff < max_diff_ns  # strict, as TUM's associate.py
    ia, jb, diff = ia[keep], jb[keep], diff[keep]
    used_a = np.zeros(len(a), bool)
    used_b = np.zeros(len(b), bool)
    pairs: list[tuple[int, int]] = []
    for k in np.lexsort((jb, ia, diff)):
        i, j = ia[k], jb[k]
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            pairs.append((i, j))
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pa, pb = np.asarray(pairs, dtype=np.int64).T
    order = np.argsort(pa)
    return pa[order], order_b[pb[order]]


# ---------------------------------------------------------------------------------------
# alignment


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = False) -> Alignment:
    """Least-squares similarity taking ``source`` (N, 3) onto ``target`` (N, 3) (Umeyama 1991).

    Minimises sum ||target_i - (scale * R @ source_i + t)||^2 over rotations R (det +1), t and,
    when ``with_scale``, scale > 0.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise TrajectoryEvalError(f"alignment needs two (N, 3) arrays, got {source.shape} and {target.shape}")
    if len(source) < 3:
        raise TrajectoryEvalError(f"alignment needs at least 3 pairs, got {len(source)}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    ds, dt = source - mu_s, target - mu_t
    cov = dt.T @ ds / len(source)  # Sigma_xy of the paper, x = target, y = source
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:  # the best orthogonal map is a reflection: flip
        S[2, 2] = -1.0
    R = U @ S @ Vt
    scale = 1.0
    if with_scale:
        var_s = np.mean(np.sum(ds**2, axis=1))
        if var_s <= 0.0:
            raise TrajectoryEvalError("cannot estimate scale: the estimate's positions do not spread")
        scale = float(np.sum(D * np.diag(S)) / var_s)
    return Alignment(R=R, t=mu_t - scale * R @ mu_s, scale=scale)


def align(est_poses: np.ndarray, gt_poses: np.ndarray, method: str = "se3") -> Alignment:
    """Alignment of the estimate's positions to the ground truth's ('se3', 'sim3' or 'none')."""
    if method == "none":
        return Alignment(R=np.eye(3), t=np.zeros(3))
    if method not in ALIGNMENTS:
        raise TrajectoryEvalError(f"unknown alignment {method!r} (expected one of {', '.join(ALIGNMENTS)})")
    return umeyama(est_poses[:, :3, 3], gt_poses[:, :3, 3], with_scale=method == "sim3")


# ---------------------------------------------------------------------------------------
# errors


def ate_errors(est_poses: np.ndarray, gt_poses: np.ndarray) -> np.ndarray:
    """Per-pose position error (m) of already aligned, already associated poses."""
    return np.linalg.norm(est_poses[:, :3, 3] - gt_poses[:, :3, 3], axis=1)


def _rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (rad) of (N, 3, 3) rotations, stable near 0 and pi."""
    return np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1)


def rpe_pairs(gt_poses: np.ndarray, delta: float, unit: str = "frames") -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) for the RPE: j = i + delta frames, or the first j >= delta metres on."""
    n = len(gt_poses)
    if unit == "frames":
        step = int(delta) if math.isfinite(delta) else 0
        if step < 1 or step != delta:
            raise TrajectoryEvalError(f"RPE delta in frames must be a positive integer, got {delta}")
        i = np.arange(max(n - step, 0))
        return i, i + step
    if unit == "m":
        if not (math.isfinite(delta) and delta > 0):
            raise TrajectoryEvalError(f"RPE delta in metres must be positive, got {delta}")
        steps = np.linalg.norm(np.diff(gt_poses[:, :3, 3], axis=0), axis=1)
        dist = np.concatenate([[0.0], np.cumsum(steps)])
        j = np.searchsorted(dist, dist + delta, side="left")
        i = np.arange(n)
        valid = j < n
        return i[valid], j[valid]
    raise TrajectoryEvalError(f"unknown RPE delta unit {unit!r} (expected one of {', '.join(DELTA_UNITS)})")


def rpe_errors(
    est_poses: np.ndarray, gt_poses: np.ndarray, delta: float = 1, unit: str = "frames"
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair RPE: translation (m) and rotation (rad) of E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)."""
    i, j = rpe_pairs(gt_poses, delta, unit)
    rel_gt = np.linalg.inv(gt_poses[i]) @ gt_poses[j]
    rel_est = np.linalg.inv(est_poses[i]) @ est_poses[j]
    E = np.linalg.inv(rel_gt) @ rel_est
    return np.linalg.norm(E[:, :3, 3], axis=1), _rotation_angle(E[:, :3, :3])


def associated_poses(
    est: Trajectory, gt: Trajectory, by: str = "time", max_diff_s: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """(est_poses, gt_poses) paired by timestamp ('time') or by frame index ('index')."""
    if by == "index":
        if len(est) != len(gt):
            raise TrajectoryEvalError(
                f"frame-indexed trajectories differ in length: estimate {len(est)}, ground truth {len(gt)}"
            )
        return est.poses, gt.poses
    if by != "time":
        raise TrajectoryEvalError(f"unknown association {by!r} (expected 'time' or 'index')")
    if not (math.isfinite(max_diff_s) and 0 < max_diff_s <= MAX_DIFF_LIMIT_S):
        raise TrajectoryEvalError(
            f"--max-diff must be a positive number of seconds up to {MAX_DIFF_LIMIT_S:g}, got {max_diff_s:g}"
        )
    ie, ig = associate(est.stamps_ns, gt.stamps_ns, max_diff_s)
    if len(ie) < 3:
        raise TrajectoryEvalError(
            f"only {len(ie)} poses associate within {max_diff_s} s: are both trajectories on the same clock?"
        )
    return est.poses[ie], gt.poses[ig]


def evaluate(
    est: Trajectory,
    gt: Trajectory,
    *,
    by: str = "time",
    max_diff_s: float = 0.02,
    alignment: str = "se3",
    delta: float = 1,
    delta_unit: str = "frames",
) -> TrajectoryErrors:
    """ATE (after alignment) and RPE of ``est`` against ``gt``."""
    est_poses, gt_poses = associated_poses(est, gt, by, max_diff_s)
    transform = align(est_poses, gt_poses, alignment)
    aligned = transform.apply(est_poses)
    trans, rot = rpe_errors(aligned, gt_poses, delta, delta_unit)
    return TrajectoryErrors(
        pairs=len(gt_poses),
        alignment=transform,
        ate=ErrorStats.of(ate_errors(aligned, gt_poses)),
        rpe_trans=ErrorStats.of(trans),
        rpe_rot=ErrorStats.of(rot),
        delta=delta,
        delta_unit=delta_unit,
    )
