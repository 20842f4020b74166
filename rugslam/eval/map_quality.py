"""Map quality against the simulator's truth: `rugslam eval map SIM_DIR OUT_DIR`.

Truth: a point is dynamic when its ground-truth instance (high 16 bits of
SIM_DIR/ground_truth/labels/NNNNNN.label) is non-zero, i.e. it lies on an actor (moving or
standing). The estimate: OUT_DIR/labels/NNNNNN.label (9 kept, 251 removed, 0 unused).
Points labelled 0 (unused: invalid, out of range, not processed) are excluded from every
score, point-wise and voxel-wise, and counted apart (``unused``), so a method cannot hide a
point by not labelling it without that showing. Sweeps without a label file (an interrupted
run) are left out; at least one is needed.

Scores, each named by its protocol:
- point-wise, the KTH DynamicMap benchmark's accuracies: SA = static points kept / static
  points, DA = dynamic points removed / dynamic points, AA = sqrt(SA * DA);
- ERASOR's voxel protocol at ``voxel_m`` (0.2 m): every point placed in ``map`` with the
  ground-truth pose at its own time (the truth's sweep-start poses interpolated, Slerp /
  linear, at the point's time field, in 16 steps per sweep); a static voxel holds a static
  truth point, a dynamic voxel a dynamic one (a voxel may be both); a voxel is preserved if a
  kept point of that kind lies in it. PR = preserved static voxels / static voxels, RR = 1 -
  preserved dynamic voxels / dynamic voxels, F1 their harmonic mean;
- ghosts: of OUT_DIR/static_map.pcd's points, after aligning OUT_DIR/poses_tum.txt to the
  truth (SE(3) Umeyama on positions, rugslam.eval.trajectory), the share whose voxel holds
  dynamic truth and whose 27 neighbouring voxels hold no static truth: points on where an
  actor was, away from anything static (skipped, None, without static_map.pcd).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rugslam.errors import RugslamError
from rugslam.geometry import interpolate_pose, voxel_keys
from rugslam.io.labels import MOVING, STATIC, UNUSED, label_path, read_labels
from rugslam.types import NS_PER_S, Trajectory

#: time steps per sweep at which the ground-truth pose is interpolated for placing points
POSE_STEPS = 16


class MapEvalError(RugslamError):
    """Inputs of the map evaluation that are missing or do not fit together."""


@dataclass
class MapQuality:
    """Counts behind the scores (add two with + to pool recordings)."""

    sweeps: int = 0
    unused: int = 0  # points labelled 0, excluded
    static_points: int = 0
    static_kept: int = 0
    dynamic_points: int = 0
    dynamic_removed: int = 0
    static_voxels: int = 0
    static_voxels_kept: int = 0
    dynamic_voxels: int = 0
    dynamic_voxels_kept: int = 0
    map_points: int = 0
    ghost_points: int = 0
    has_map: bool = False

    def __add__(self, o: MapQuality) -> MapQuality:
        kw = {k: getattr(self, k) + getattr(o, k) for k in asdict(self) if k != "has_map"}
        return MapQuality(**kw, has_map=self.has_map and o.has_map)

    @property
    def sa(self) -> float:
        return self.static_kept / self.static_points if self.static_points else 1.0

    @property
    def da(self) -> float:
        return self.dynamic_removed / self.dynamic_points if self.dynamic_points else 1.0

    @property
    def aa(self) -> float:
        return math.sqrt(self.sa * self.da)

    @property
    def pr(self) -> float:
        return self.static_voxels_kept / self.static_voxels if self.static_voxels else 1.0

    @property
    def rr(self) -> float:
        return 1.0 - self.dynamic_voxels_kept / self.dynamic_voxels if self.dynamic_voxels else 1.0

    @property
    def f1(self) -> float:
        return 2 * self.pr * self.rr / (self.pr + self.rr) if self.pr + self.rr > 0 else 0.0

    @property
    def ghosts(self) -> float | None:
        if not self.has_map:
            return None
        return self.ghost_points / self.map_points if self.map_points else 0.0

    def scores(self) -> dict[str, float | None]:
        return {"SA": self.sa, "DA": self.da, "AA": self.aa, "PR": self.pr, "RR": self.rr, "F1": self.f1,
                "ghosts": self.ghosts}  # fmt: skip

    def to_json(self) -> str:
        return json.dumps({**asdict(self), **self.scores()}, indent=2)

    def format(self) -> str:
        g = self.ghosts
        ghost = (
            "n/a (no static_map.pcd)"
            if g is None
            else f"{100 * g:.3f} % ({self.ghost_points} of {self.map_points})"
        )
        return "\n".join(
            [
                f"sweeps {self.sweeps}, points {self.static_points + self.dynamic_points} scored, "
                f"{self.unused} unused (label 0, excluded)",
                "point-wise (KTH DynamicMap benchmark)",
                f"  SA {100 * self.sa:.3f} %  static kept {self.static_kept} of {self.static_points}",
                f"  DA {100 * self.da:.3f} %  dynamic removed {self.dynamic_removed} "
                f"of {self.dynamic_points}",
                f"  AA {100 * self.aa:.3f} %",
                "voxel-wise at 0.2 m (ERASOR)",
                f"  PR {100 * self.pr:.3f} %  static voxels kept {self.static_voxels_kept} "
                f"of {self.static_voxels}",
                f"  RR {100 * self.rr:.3f} %  dynamic voxels kept {self.dynamic_voxels_kept} "
                f"of {self.dynamic_voxels}",
                f"  F1 {self.f1:.4f}",
                f"ghosts {ghost}",
            ]
        )


# ---------------------------------------------------------------------------------------
# points in map with the true pose at each point's time


def place_points(
    xyz: np.ndarray, rel_s: np.ndarray | None, T_start: np.ndarray, T_next: np.ndarray | None, period_s: float
) -> np.ndarray:
    """(N, 3) lidar points to ``map``: each with the pose at its own time, the sweep-start pose
    ``T_start`` interpolated towards the next sweep's ``T_next`` (period ``period_s`` apart)
    in POSE_STEPS steps; the start pose alone without times or a next pose."""
    xyz = np.asarray(xyz, np.float64)
    if rel_s is None or T_next is None or period_s <= 0 or len(xyz) == 0:
        return xyz @ T_start[:3, :3].T + T_start[:3, 3]
    step = np.clip((np.asarray(rel_s, np.float64) / period_s * POSE_STEPS).astype(np.int64), 0, POSE_STEPS)
    out = np.empty_like(xyz)
    order = np.argsort(step, kind="stable")
    bounds = np.searchsorted(step[order], np.arange(POSE_STEPS + 2))
    for k in range(POSE_STEPS + 1):
        sel = order[bounds[k] : bounds[k + 1]]
        if len(sel):
            T = interpolate_pose(T_start, T_next, (k + 0.5) / POSE_STEPS)
            out[sel] = xyz[sel] @ T[:3, :3].T + T[:3, 3]
    return out


@dataclass
class TruthSweep:
    """One sweep of a simulator recording: points in ``map`` (true poses), truth labels."""

    index: int
    stamp_ns: int
    xyz_lidar: np.ndarray  # (N, 3) m, as in the bag
    rel_s: np.ndarray | None  # (N,) s after stamp_ns
    points_map: np.ndarray  # (N, 3) m
    instance: np.ndarray  # (N,) truth instance id (0 static)
    intensity: np.ndarray | None


def iter_truth_sweeps(sim_dir: str | Path) -> Iterator[TruthSweep]:
    """The recording's sweeps in bag order with their truth labels and true placement."""
    from rugslam.io.bag_reader import open_bag
    from rugslam.io.frames import find_topics
    from rugslam.io.pointcloud2 import sweep_from_pointcloud2
    from rugslam.io.poses import read_tum

    sim = Path(sim_dir)
    gt = sim / "ground_truth"
    if not gt.is_dir():
        raise MapEvalError(f"{sim}: no ground_truth folder (not a `rugslam sim` output)")
    poses_path, labels_dir = gt / "lidar_poses_tum.txt", gt / "labels"
    if not poses_path.is_file() or not labels_dir.is_dir():
        raise MapEvalError(f"{gt}: needs lidar_poses_tum.txt and labels/ (not a `rugslam sim` output)")
    poses = read_tum(poses_path)
    with open_bag(sim / "bag") as bag:
        topic = find_topics(bag).lidar
        if topic is None:
            raise MapEvalError(f"{sim / 'bag'}: no lidar topic")
        for k, (_, _, msg) in enumerate(bag.messages([topic])):
            if k >= len(poses):
                raise MapEvalError(f"{sim}: more sweeps in the bag than poses in {poses_path.name}")
            sweep = sweep_from_pointcloud2(msg)
            truth = read_labels(label_path(labels_dir, k), len(sweep))
            T_next, period = _next_pose(poses, k)
            pts = place_points(sweep.xyz, sweep.time, poses.poses[k], T_next, period)
            yield TruthSweep(k, sweep.stamp_ns, sweep.xyz, sweep.time, pts, (truth >> 16).astype(np.int64),
                             sweep.intensity)  # fmt: skip


def _next_pose(poses: Trajectory, k: int) -> tuple[np.ndarray | None, float]:
    if len(poses) < 2:
        return None, 0.0
    j = min(k + 1, len(poses) - 1)
    i = j - 1
    period = (int(poses.stamps_ns[j]) - int(poses.stamps_ns[i])) / NS_PER_S
    if k + 1 < len(poses):
        return poses.poses[k + 1], period
    # the last sweep: the previous sweep's motion once more
    T_next = poses.poses[k] @ (np.linalg.inv(poses.poses[k - 1]) @ poses.poses[k])
    return T_next, period


# ---------------------------------------------------------------------------------------
# the scores


class _KeySet:
    """A growing set of int64 voxel keys, merged in batches to stay cheap.

    Why the batch grows with the set: merging is a sort of the whole set, so merging every
    fixed number of sweeps costs the set's size that many times over and a long run (a 10-minute
    recording: millions of voxels, 6000 sweeps) spends many minutes there. Merging once the
    pending keys are as many as the merged ones keeps the sorts' total within a few times the
    final set's (and the pending memory within about the set's own)."""

    #: pending keys that always wait for a merge (a small set merges rarely, not every sweep)
    MIN_PENDING = 1 << 20

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._pending = 0
        self._merged = np.zeros(0, np.int64)

    def add(self, keys: np.ndarray) -> None:
        part = np.unique(keys)
        self._parts.append(part)
        self._pending += len(part)
        if self._pending >= max(len(self._merged), self.MIN_PENDING):
            self.merge()

    def merge(self) -> np.ndarray:
        if self._parts:
            self._merged = np.unique(np.concatenate([self._merged, *self._parts]))
            self._parts, self._pending = [], 0
        return self._merged


def score_labels(
    truth_dynamic: np.ndarray, labels: np.ndarray, keys: np.ndarray, sets: dict[str, _KeySet], q: MapQuality
) -> None:
    """Add one sweep: truth (N,) bool, estimated labels (N,), voxel keys (N,) of the points."""
    bad = ~np.isin(labels, (UNUSED, STATIC, MOVING))
    if bad.any():
        raise MapEvalError(f"label value {int(labels[bad][0])} is not 0, 9 or 251")
    used = labels != UNUSED
    kept = labels == STATIC
    st, dy = used & ~truth_dynamic, used & truth_dynamic
    q.sweeps += 1
    q.unused += int((~used).sum())
    q.static_points += int(st.sum())
    q.static_kept += int((st & kept).sum())
    q.dynamic_points += int(dy.sum())
    q.dynamic_removed += int((dy & ~kept).sum())
    sets["static"].add(keys[st])
    sets["static_kept"].add(keys[st & kept])
    sets["dynamic"].add(keys[dy])
    sets["dynamic_kept"].add(keys[dy & kept])


def evaluate_map(sim_dir: str | Path, out_dir: str | Path, voxel_m: float = 0.2) -> MapQuality:
    """Score OUT_DIR's labels (and static_map.pcd) against SIM_DIR's truth (see the module doc)."""
    out = Path(out_dir)
    labels_dir = out / "labels"
    if not labels_dir.is_dir():
        raise MapEvalError(f"{out}: no labels/ folder (run `rugslam map` with cleaning on)")
    if not any(labels_dir.glob("*.label")):
        raise MapEvalError(f"{labels_dir}: no .label files")
    q = MapQuality()
    sets = {k: _KeySet() for k in ("static", "static_kept", "dynamic", "dynamic_kept")}
    for s in iter_truth_sweeps(sim_dir):
        path = label_path(labels_dir, s.index)
        if not path.is_file():
            continue
        labels = read_labels(path, len(s.points_map))
        score_labels(s.instance != 0, labels, voxel_keys(s.points_map, voxel_m), sets, q)
    if q.sweeps == 0:
        raise MapEvalError(f"{labels_dir}: no label file matches a sweep of {sim_dir}")
    static, dynamic = sets["static"].merge(), sets["dynamic"].merge()
    q.static_voxels, q.dynamic_voxels = len(static), len(dynamic)
    q.static_voxels_kept, q.dynamic_voxels_kept = (
        len(sets["static_kept"].merge()),
        len(sets["dynamic_kept"].merge()),
    )
    map_path = out / "static_map.pcd"
    if map_path.is_file():
        q.has_map = True
        pts = _aligned_map(
            map_path, out / "poses_tum.txt", Path(sim_dir) / "ground_truth" / "lidar_poses_tum.txt"
        )
        q.map_points = len(pts)
        q.ghost_points = int(ghost_mask(pts, static, dynamic, voxel_m).sum())
    return q


def _aligned_map(map_path: Path, est_poses: Path, gt_poses: Path) -> np.ndarray:
    from rugslam.eval.trajectory import associate, umeyama
    from rugslam.io.poses import read_tum
    from rugslam.mapping.export import read_pcd

    pts = read_pcd(map_path)
    if not est_poses.is_file():
        raise MapEvalError(f"{est_poses}: missing (needed to align static_map.pcd to the truth)")
    est, gt = read_tum(est_poses), read_tum(gt_poses)
    ia, ib = associate(est.stamps_ns, gt.stamps_ns, 0.02)
    if len(ia) < 3:
        raise MapEvalError(f"{est_poses}: fewer than 3 poses match the truth's stamps")
    a = umeyama(est.poses[ia, :3, 3], gt.poses[ib, :3, 3])
    return pts @ a.R.T + a.t


def ghost_mask(
    points: np.ndarray, static_keys: np.ndarray, dynamic_keys: np.ndarray, voxel_m: float
) -> np.ndarray:
    """Per map point (M, 3): its voxel holds dynamic truth and its 27 neighbours no static truth
    (key arrays sorted, unique)."""
    if len(points) == 0:
        return np.zeros(0, bool)
    keys = voxel_keys(points, voxel_m)
    on_dyn = _member(keys, dynamic_keys)
    cand = np.flatnonzero(on_dyn)
    near_static = np.zeros(len(cand), bool)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                shifted = voxel_keys(points[cand] + np.array([dx, dy, dz]) * voxel_m, voxel_m)
                near_static |= _member(shifted, static_keys)
    out = np.zeros(len(points), bool)
    out[cand[~near_static]] = True
    return out


def _member(keys: np.ndarray, sorted_keys: np.ndarray) -> np.ndarray:
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), bool)
    pos = np.clip(np.searchsorted(sorted_keys, keys), 0, len(sorted_keys) - 1)
    return sorted_keys[pos] == keys
