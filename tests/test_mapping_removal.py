"""Removal of dynamic points by tracks and by residual + free space, on a ray-cast scene."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_scene import PERIOD_NS, TREE, person_track, sweep

from rugslam.config import MappingConfig
from rugslam.io.labels import MOVING, STATIC, UNUSED
from rugslam.mapping.removal import StaticMapper
from rugslam.mapping.static_map import points_in_boxes
from rugslam.mapping.track_boxes import BoxSettings, TrackBoxes
from rugslam.types import Box3D, Futures, TrackedObject

SWEEPS = 30


@pytest.fixture(scope="module")
def scene():
    return [sweep(k) for k in range(SWEEPS)]


def run(scene, cfg: MappingConfig, tracks=lambda k: []) -> tuple[StaticMapper, dict[int, np.ndarray]]:
    mapper = StaticMapper(cfg, voxel_m=0.2)
    labels: dict[int, np.ndarray] = {}

    def take(done):
        for i, lab in done:
            assert i not in labels  # each sweep is labelled once
            labels[i] = lab

    for s in scene:
        take(mapper.add_sweep(s.index, s.points, s.times_ns, None, tracks(s.index), s.T_map_lidar))
    take(mapper.finish())
    assert sorted(labels) == list(range(len(scene)))
    for s in scene:
        assert len(labels[s.index]) == len(s.points)
    return mapper, labels


def share(labels, scene, which, value, sweeps=None) -> float:
    ks = range(len(scene)) if sweeps is None else sweeps
    lab = np.concatenate([labels[k][which(scene[k])] for k in ks])
    return float(np.mean(lab == value)) if len(lab) else float("nan")


def person(s):
    return s.dynamic


def static(s):
    return ~s.dynamic


def tree(s):
    return s.tree


def test_scene_has_a_walker_and_a_tree_coming_into_view(scene):
    assert all(s.dynamic.sum() > 50 for s in scene)
    assert scene[0].tree.sum() == 0 and scene[-1].tree.sum() > 20


def test_a_tracked_walker_is_removed_and_the_scene_kept(scene):
    mapper, labels = run(scene, MappingConfig(residual=False), lambda k: [person_track(k)])
    assert share(labels, scene, person, MOVING) == 1.0
    assert share(labels, scene, static, STATIC) > 0.99  # the ground under the feet goes too
    assert share(labels, scene, tree, STATIC) == 1.0
    # no trail in the clean map; the raw map keeps it
    box = np.r_[[7.0, -3.5 + 1.4 * 1.5, 0.85, 0.0], [0.5, 1.4 * 3 + 0.5, 1.7]]  # the walked strip
    above_ground = lambda p: p[:, 2] > 0.3  # noqa: E731
    clean, raw = mapper.static_points(), mapper.raw_points()
    assert not np.any(points_in_boxes(clean, box, 0.0, 0.0) & above_ground(clean))
    assert np.sum(points_in_boxes(raw, box, 0.0, 0.0) & above_ground(raw)) > 100


def test_tentative_frames_are_cleaned_once_the_track_is_confirmed(scene):
    """The tracker reports the walker from sweep 3 on (confirmed after 3 frames)."""
    late = lambda k: [person_track(k)] if k >= 3 else []  # noqa: E731
    _, labels = run(scene, MappingConfig(residual=False), late)
    assert share(labels, scene, person, MOVING, range(3)) == 1.0
    # without the delay buffer those sweeps were committed before the track existed
    _, labels = run(scene, MappingConfig(residual=False, delay_sweeps=0), late)
    assert share(labels, scene, person, MOVING, range(3)) < 0.2


def test_a_dead_tracks_predicted_box_keeps_removing_for_its_horizon(scene):
    cfg = MappingConfig(residual=False, forward_horizon_s=0.5, mover_forward_horizon_s=None)
    _, labels = run(scene, cfg, lambda k: [person_track(k)] if k <= 10 else [])
    assert share(labels, scene, person, MOVING, range(11, 15)) == 1.0  # 0.5 s of constant velocity
    assert share(labels, scene, person, MOVING, range(20, SWEEPS)) == 0.0  # then nothing


def test_residual_removes_an_untracked_walker_and_keeps_new_structure(scene):
    mapper, labels = run(scene, MappingConfig(residual=True))
    assert share(labels, scene, person, MOVING) > 0.85
    assert share(labels, scene, static, STATIC) > 0.999
    assert share(labels, scene, tree, STATIC) == 1.0  # first seen late, never seen through
    assert sum(c.by_residual for c in mapper.counts) > 0


def test_invalid_points_are_labelled_unused(scene):
    s = scene[5]
    pts = s.points.copy()
    pts[0] = np.nan
    valid = np.ones(len(pts), bool)
    valid[1:10] = False
    mapper = StaticMapper(MappingConfig(delay_sweeps=0), 0.2)
    ((index, lab),) = mapper.add_sweep(5, pts, s.times_ns, valid, [], s.T_map_lidar)
    assert index == 5 and len(lab) == len(pts)
    assert (lab[:10] == UNUSED).all() and set(lab[10:].tolist()) <= {STATIC, MOVING}


def test_the_valid_points_alone_give_the_same_labels_and_maps(scene):
    """The pipeline hands over only the valid points with their mask: the same decisions."""
    cfg = MappingConfig(delay_sweeps=2)
    full, compact = StaticMapper(cfg, 0.2), StaticMapper(cfg, 0.2)
    rng = np.random.default_rng(4)
    labels: tuple[dict, dict] = ({}, {})
    for s in scene[:8]:
        valid = rng.random(len(s.points)) > 0.1
        pts = s.points.copy()
        pts[~valid] = np.nan
        pts[np.flatnonzero(valid)[0]] = np.inf  # a valid point that is not finite is left out too
        labels[0].update(full.add_sweep(s.index, pts, s.times_ns, valid, [], s.T_map_lidar))
        kept = pts[valid]
        labels[1].update(compact.add_sweep(s.index, kept, s.times_ns[valid], valid, [], s.T_map_lidar))
    labels[0].update(full.finish())
    labels[1].update(compact.finish())
    assert sorted(labels[0]) == sorted(labels[1]) == [s.index for s in scene[:8]]
    for i, lab in labels[0].items():
        assert np.array_equal(lab, labels[1][i]) and (lab == UNUSED).sum() > 0
    assert np.array_equal(full.static_points(), compact.static_points())
    assert np.array_equal(full.raw_points(), compact.raw_points())
    with pytest.raises(ValueError):  # neither the whole sweep nor its valid points
        compact.add_sweep(9, np.zeros((3, 3)), np.zeros(3, np.int64), np.ones(5, bool))


def parked(k: int) -> list[TrackedObject]:
    """A 'parked trolley': a track that never moves, on the tree's box."""
    centre, size = TREE
    return [TrackedObject(k * PERIOD_NS, 7, 20, 1.0, Box3D(centre.copy(), size.copy(), 0.0), np.zeros(3))]


def test_parked_objects_are_removed_unless_asked_to_keep_them(scene):
    _, labels = run(scene, MappingConfig(residual=False), parked)
    assert share(labels, scene, tree, MOVING) == 1.0
    _, labels = run(scene, MappingConfig(residual=False, remove_stationary=False), parked)
    assert share(labels, scene, tree, STATIC) == 1.0


def test_a_late_track_deletes_what_was_committed_inside_its_box(scene):
    """An object seen (and committed) long before its track appears leaves no voxels."""
    _, _ = run(scene[:5], MappingConfig())
    cfg = MappingConfig(residual=False, delay_sweeps=2)
    late = lambda k: parked(k) if k >= 25 else []  # noqa: E731
    mapper, _ = run(scene, cfg, late)
    centre, size = TREE
    box = np.r_[centre, 0.0, size]
    assert not points_in_boxes(mapper.static_points(), box, 0.0, 0.0).any()
    assert points_in_boxes(mapper.raw_points(), box, 0.0, 0.0).sum() > 5


def record(k_s: float, centre, velocity=(1.0, 0.0, 0.0)) -> TrackedObject:
    stamp = int(round(k_s * 1e9))
    return TrackedObject(stamp, 1, 30, 1.0, Box3D(np.array(centre, float), np.array([0.5, 0.5, 1.7]), 0.0),
                         np.array(velocity, float))  # fmt: skip


def test_box_interpolation_extrapolation_and_futures():
    s = BoxSettings(
        box_margin_m=0.2, backward_horizon_s=0.3, forward_horizon_s=0.5, extrapolation_growth_mps=1.0,
        mover_backward_horizon_s=None, mover_forward_horizon_s=None,
    )  # fmt: skip
    boxes = TrackBoxes(s)
    boxes.update([record(1.0, [0, 0, 0])])
    boxes.update([record(1.2, [0.2, 0, 0])])
    h = boxes.tracks[1]
    t = (np.array([0.8, 1.1, 1.2, 1.4, 1.6, 1.8]) * 1e9).astype(np.int64)
    b, margin, valid = boxes.boxes_at(h, t)
    np.testing.assert_allclose(b[:, 0], [-0.2, 0.1, 0.2, 0.4, 0.6, 0.8])  # back, between, on, forward
    np.testing.assert_allclose(margin, [0.4, 0.2, 0.2, 0.4, 0.6, 0.8])
    assert valid.tolist() == [True, True, True, True, True, False]
    assert not boxes.boxes_at(h, np.array([int(0.6e9)]))[2][0]  # beyond the backward horizon
    # a predicted future (turning to +y) replaces constant velocity where it reaches
    fut = Futures(np.array([1]), 100_000_000, np.array([[[0.2, 0.1, 0.0], [0.2, 0.2, 0.0]]]),
                  np.zeros((1, 1, 2, 3)), np.array([False]))  # fmt: skip
    boxes.update([], fut)  # no report this sweep: the future belongs to the last present
    boxes.update([record(1.2, [0.2, 0, 0])], fut)
    b, _, _ = boxes.boxes_at(h, np.array([int(1.3e9), int(1.4e9)]))
    np.testing.assert_allclose(b[:, :2], [[0.2, 0.1], [0.2, 0.2]])


def test_real_street_scans_keep_their_walls_cars_and_road(shared_data, tmp_path):
    """Real KITTI scans of a street with parked cars through `rugslam map`, no tracks: the
    residual test may only take a sliver (a car driving ahead), never the static street."""
    import sys

    from conftest import REPO

    sys.path.insert(0, str(REPO / "tools"))
    from kitti_scans_clean import MOVING, map_kitti_scans

    _, clouds, labels = map_kitti_scans(shared_data / "kitti_scans", tmp_path, count=4)
    assert len(clouds) == 4 and all(len(c) == len(lab) for c, lab in zip(clouds, labels, strict=True))
    assert all((lab == MOVING).mean() < 0.002 for lab in labels)
