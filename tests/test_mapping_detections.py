"""Removal by the sweep's own (low-score) detection boxes: mapping.detection_min_score."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_scene import person_track, sweep

from rugslam.config import MappingConfig
from rugslam.io.labels import MOVING, STATIC
from rugslam.mapping.removal import StaticMapper

SWEEPS = 12


@pytest.fixture(scope="module")
def scene():
    return [sweep(k) for k in range(SWEEPS)]


def labels_of(scene, cfg: MappingConfig, boxes=lambda k: None) -> tuple[StaticMapper, dict[int, np.ndarray]]:
    """Every sweep through a mapper with no tracks; ``boxes(k)`` the detection boxes of sweep k."""
    mapper = StaticMapper(cfg, voxel_m=0.2)
    out: dict[int, np.ndarray] = {}
    for s in scene:
        done = mapper.add_sweep(s.index, s.points, s.times_ns, None, [], s.T_map_lidar, boxes=boxes(s.index))
        out.update(done)
    out.update(mapper.finish())
    return mapper, out


def person_box(k: int) -> np.ndarray:
    """(1, 7) the walker's box at sweep k, in map, as a detector that no tracker believed reports it."""
    return person_track(k).box.as_row()[None]


def test_a_low_score_box_removes_its_points_and_nothing_else(scene):
    mapper, labels = labels_of(scene, MappingConfig(residual=False, detection_min_score=0.3), person_box)
    person = np.concatenate([labels[s.index][s.dynamic] for s in scene])
    rest = np.concatenate([labels[s.index][~s.dynamic] for s in scene])
    assert np.all(person == MOVING)
    assert np.mean(rest == STATIC) > 0.99  # only the ground under the feet (floor margin) goes too
    assert sum(c.by_detections for c in mapper.counts) == len(person) + np.sum(rest == MOVING)
    # without the boxes (and with no tracks, no residual) every point stays
    _, bare = labels_of(scene, MappingConfig(residual=False))
    assert all(np.all(lab == STATIC) for lab in bare.values())


def test_a_null_threshold_ignores_the_boxes_byte_for_byte(scene):
    cfg = MappingConfig()  # detection_min_score: null, residual on
    mapper, with_boxes = labels_of(scene, cfg, person_box)
    _, without = labels_of(scene, cfg)
    assert sorted(with_boxes) == sorted(without) == list(range(SWEEPS))
    assert all(with_boxes[k].tobytes() == without[k].tobytes() for k in without)
    assert sum(c.by_detections for c in mapper.counts) == 0
    assert np.array_equal(mapper.static_points(), labels_of(scene, cfg)[0].static_points())
