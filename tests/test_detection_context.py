"""The scene's memory as a detection cue: static and motion evidence on ray-cast synthetic scenes."""

from __future__ import annotations

import numpy as np

from rugslam.config import DetectionConfig, SceneContextConfig
from rugslam.geometry import transform_points
from rugslam.objects.detection.classifier import CLASS_NAMES, ClusterClassifier
from rugslam.objects.detection.clusters import N_FEATURES
from rugslam.objects.detection.context import (
    ContextDetector,
    MovedTracks,
    SceneMemory,
    sample_cluster_points,
)
from rugslam.objects.detection.lidar import OTHER_CLASS_ID, LidarDetector
from rugslam.types import NS_PER_S, SemanticClass, TrackReport

SENSOR_HEIGHT_M = 1.0
T0 = 1_700_000_000 * NS_PER_S


def pose(x: float, y: float = 0.0) -> np.ndarray:
    """The lidar at (x, y) m, SENSOR_HEIGHT_M above the flat ground z = 0, axes as map's."""
    T = np.eye(4)
    T[:3, 3] = [x, y, SENSOR_HEIGHT_M]
    return T


Box = tuple[np.ndarray, np.ndarray]


def cast(T_map_lidar: np.ndarray, boxes: list[Box]) -> tuple[np.ndarray, np.ndarray]:
    """A 0.4 x 0.4 deg scan of the ground plane z = 0 and axis-aligned boxes (lo (3,), hi (3,) m in map).

    Returns the hits (N, 3) in the lidar frame and which box each hit (-1: ground)."""
    az = np.radians(np.arange(-180.0, 180.0, 0.4))
    el = np.radians(np.arange(-25.0, 5.0, 0.4))
    a, e = np.meshgrid(az, el)
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    o = T_map_lidar[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_best = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        hit = np.full(len(d), -1)
        for k, (lo, hi) in enumerate(boxes):  # slab test
            t1, t2 = (lo - o) / d, (hi - o) / d
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            ok = (far >= near) & (near > 0) & (near < t_best)
            t_best = np.where(ok, near, t_best)
            hit[ok] = k
    keep = np.isfinite(t_best) & (t_best < 60.0)
    pts_map = o + d[keep] * t_best[keep, None]
    return transform_points(np.linalg.inv(T_map_lidar), pts_map), hit[keep]


def box_at(x: float, y: float, size: float = 0.6, height: float = 1.6) -> Box:
    return np.array([x - size / 2, y - size / 2, 0.0]), np.array([x + size / 2, y + size / 2, height])


def evidence_of_box(memory: SceneMemory, T: np.ndarray, scene, target: int, stamp_ns: int):
    xyz, hit = cast(T, scene)
    labels = np.where(hit == target, 0, -1)
    assert np.sum(labels == 0) > 20
    return memory.evidence(xyz, labels, 1, T, stamp_ns)


def test_cluster_points_are_sampled_evenly_per_cluster():
    labels = np.array([1, 0, 1, -1, 1, 1, 0, 1])
    idx, seg = sample_cluster_points(labels, 2, 3)
    assert seg.tolist() == [0, 0, 1, 1, 1]
    assert set(labels[idx[seg == 1]].tolist()) == {1} and len(set(idx.tolist())) == 5


def test_a_static_box_seen_from_two_poses_has_static_evidence():
    cfg = SceneContextConfig(static_min_age_s=5.0)
    memory = SceneMemory(cfg)
    trunk = [box_at(10.0, 2.0, size=0.5, height=3.0)]
    xyz, _ = cast(pose(0.0), trunk)
    memory.remember(xyz, pose(0.0), T0)
    # 6 s later from 4 m farther along: the same place seen occupied, never through
    ev = evidence_of_box(memory, pose(4.0, -1.0), trunk, 0, T0 + 6 * NS_PER_S)
    assert ev.occupied[0, 0] > 0.6 and ev.free[0, 0] == 0.0  # the side the first pose did not see: hidden
    assert ev.static(cfg).tolist() == [True] and ev.moving(cfg).tolist() == [False]
    # the same sweep only 2 s back is not old enough: a stopped actor would look like that
    memory2 = SceneMemory(cfg)
    memory2.remember(xyz, pose(0.0), T0)
    ev2 = evidence_of_box(memory2, pose(4.0, -1.0), trunk, 0, T0 + 2 * NS_PER_S)
    assert ev2.static(cfg).tolist() == [False]


def test_a_box_moving_into_free_space_has_motion_evidence():
    cfg = SceneContextConfig()
    memory = SceneMemory(cfg)
    wall = box_at(25.0, 0.0, size=2.0, height=3.0)  # something behind: the past rays end on it
    for k in range(3):  # three past sweeps, 0.5 s apart, the box elsewhere
        xyz, _ = cast(pose(0.3 * k), [wall, box_at(12.0, -3.0)])
        memory.remember(xyz, pose(0.3 * k), T0 + k * NS_PER_S // 2)
    # then the box stands where their rays went through to the wall
    ev = evidence_of_box(memory, pose(1.0), [wall, box_at(12.0, 0.0)], 1, T0 + 16 * NS_PER_S // 10)
    assert np.all(ev.free[0] > 0.6)  # its lowest points: the past rays hit the ground just behind them
    assert ev.moving(cfg).tolist() == [True] and ev.static(cfg).tolist() == [False]
    # one past sweep is not enough evidence (motion_min_sweeps)
    assert not ev.moving(cfg.model_copy(update={"motion_min_sweeps": 4})).any()


def test_a_box_coming_out_of_occlusion_has_no_motion_evidence():
    cfg = SceneContextConfig()
    memory = SceneMemory(cfg)
    target = box_at(15.0, 0.0, size=0.8)
    occluder = box_at(6.0, 0.0, size=1.5, height=3.0)  # hides the target from the first pose
    xyz, hit = cast(pose(0.0), [target, occluder])
    assert not np.any(hit == 0)  # the target is not seen at all from there
    memory.remember(xyz, pose(0.0), T0)
    # from 4 m to the side the target shows; the first pose's rays towards it ended nearer
    ev = evidence_of_box(memory, pose(0.0, 4.0), [target, occluder], 0, T0 + NS_PER_S)
    assert ev.free[0, 0] < 0.1
    assert ev.moving(cfg).tolist() == [False] and ev.static(cfg).tolist() == [False]


def test_only_past_sweeps_count_and_images_are_held_per_interval():
    memory = SceneMemory(SceneContextConfig(interval_s=0.5, history_s=2.0))
    xyz, _ = cast(pose(0.0), [])
    held = [memory.remember(xyz, pose(0.0), T0 + k * NS_PER_S // 10) for k in range(40)]
    assert sum(held) == 8 and len(memory) == 5  # one per 0.5 s, the last 2 s (+1) kept
    ev = memory.evidence(xyz, np.zeros(len(xyz), np.int64), 1, pose(0.0), T0)
    assert ev.free.shape == (1, 0) and not ev.static(memory.cfg).any()


def _fixed_classifier(name: str) -> ClusterClassifier:
    """A classifier that always says ``name`` (zero weights, one bias)."""
    b = np.zeros(len(CLASS_NAMES))
    b[CLASS_NAMES.index(name)] = 10.0
    return ClusterClassifier(
        [(np.zeros((len(CLASS_NAMES), N_FEATURES)), b)], np.zeros(N_FEATURES), np.ones(N_FEATURES),
        CLASS_NAMES, {"person": np.array([0.6, 0.35, 1.75]), "trolley": np.array([1.0, 0.6, 1.0])},
    )  # fmt: skip


def _run(detector: ContextDetector, scenes, poses, dt_s: float = 0.5):
    out = []
    for k, (scene, T) in enumerate(zip(scenes, poses, strict=True)):
        xyz, _ = cast(T, scene)
        out.append(detector.detect(xyz, T0 + int(k * dt_s * NS_PER_S), T))
    return out


def test_an_unknown_mover_comes_out_as_class_other():
    cfg = DetectionConfig(context=SceneContextConfig(enabled=True))
    detector = ContextDetector(cfg, LidarDetector(cfg, _fixed_classifier("clutter")))
    wall = box_at(25.0, 0.0, size=2.0, height=2.4)
    # a box crossing the robot's path, 1.2 m per 0.5 s, while the robot drives on
    scenes = [[wall, box_at(12.0, -3.0 + 1.2 * k)] for k in range(5)]
    found = _run(detector, scenes, [pose(0.3 * k) for k in range(5)])
    assert not found[0]  # no past: nothing moved yet, and the classifier says clutter
    last = [d for d in found[-1] if d.class_id == OTHER_CLASS_ID]
    assert len(last) == 1
    centre = transform_points(pose(1.2), last[0].box.center[None, :3])[0]
    assert np.hypot(centre[0] - 12.0, centre[1] - 1.8) < 0.5
    assert all(d.class_id == OTHER_CLASS_ID for f in found for d in f)  # the wall never moves
    # report_other off: the static rule alone, nothing reported
    off = cfg.model_copy(update={"context": cfg.context.model_copy(update={"report_other": False})})
    quiet = ContextDetector(off, LidarDetector(off, _fixed_classifier("clutter")))
    assert not any(_run(quiet, scenes, [pose(0.3 * k) for k in range(5)]))


def test_a_trunk_called_person_is_dropped_but_a_moved_track_keeps_its_person():
    cfg = DetectionConfig(context=SceneContextConfig(enabled=True, static_min_age_s=2.0))
    person = int(SemanticClass.PERSON)
    trunk = [box_at(10.0, 2.0, size=0.4, height=2.4)]
    poses = [pose(0.5 * k) for k in range(7)]
    plain = ContextDetector(cfg, LidarDetector(cfg, _fixed_classifier("person")))
    found = _run(plain, [trunk] * 7, poses)
    assert [len(f) for f in found][:4] == [1, 1, 1, 1]  # not yet 2 s of history
    assert all(len(f) == 0 for f in found[5:])  # then static evidence: clutter
    # a track that walked here (moved > track_moved_m) and stopped is exempt
    kept = ContextDetector(cfg, LidarDetector(cfg, _fixed_classifier("person")))
    moved = MovedTracks(cfg.context.track_moved_m, cfg.context.track_exempt_m)
    for k, x in enumerate((7.0, 8.5, 10.0)):
        report = TrackReport(
            T0 + k * NS_PER_S, np.array([4]), np.array([[x, 2.0, 1.2, 0, 0.6, 0.35, 1.75]]),
            np.zeros((1, 3)), np.ones(1), np.array([person]), np.full((1, 4), np.nan),
        )  # fmt: skip
        moved.update(report)
    kept.tracks = moved
    found = _run(kept, [trunk] * 7, poses)
    assert all(len(f) == 1 and f[0].class_id == person for f in found)
