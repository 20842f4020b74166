"""`rugslam eval map`: hand-known scores, the ghost rule, and one-line errors on bad input."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from sim_helpers import tiny_scenario

from rugslam.cli import main
from rugslam.eval.map_quality import (
    MapEvalError,
    MapQuality,
    _KeySet,
    evaluate_map,
    ghost_mask,
    iter_truth_sweeps,
    score_labels,
)
from rugslam.geometry import voxel_keys
from rugslam.io.labels import MOVING, STATIC, UNUSED, label_path, read_labels, write_labels
from rugslam.io.poses import read_tum, write_tum
from rugslam.mapping.export import write_pcd
from rugslam.sim.record import record

# -- hand cases ----------------------------------------------------------------------------
# 10 points: 6 static in 3 voxels (2 each), 4 dynamic in 2 voxels (2 each), one point unused
XYZ = np.array(
    [[0.05, 0, 0], [0.1, 0, 0], [0.45, 0, 0], [0.5, 0, 0], [0.85, 0, 0], [0.9, 0, 0],
     [2.05, 0, 0], [2.1, 0, 0], [2.45, 0, 0], [2.5, 0, 0], [5.0, 0, 0]]
)  # fmt: skip
DYN = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 0], bool)


def scores(labels: list[int]) -> MapQuality:
    q = MapQuality()
    sets = {k: _KeySet() for k in ("static", "static_kept", "dynamic", "dynamic_kept")}
    score_labels(DYN, np.array(labels, np.uint32), voxel_keys(XYZ, 0.2), sets, q)
    q.static_voxels, q.dynamic_voxels = len(sets["static"].merge()), len(sets["dynamic"].merge())
    q.static_voxels_kept, q.dynamic_voxels_kept = (
        len(sets["static_kept"].merge()),
        len(sets["dynamic_kept"].merge()),
    )
    return q


S, M, U = STATIC, MOVING, UNUSED


def test_perfect_labelling():
    q = scores([S] * 6 + [M] * 4 + [U])
    assert (q.sa, q.da, q.aa, q.pr, q.rr, q.f1) == (1, 1, 1, 1, 1, 1)
    assert q.unused == 1 and q.static_points == 6 and q.static_voxels == 3 and q.dynamic_voxels == 2


def test_removing_nothing():
    q = scores([S] * 11)
    assert (q.sa, q.da, q.aa) == (1, 0, 0)
    assert (q.pr, q.rr, q.f1) == (1, 0, 0)
    assert q.unused == 0 and q.static_points == 7  # the last point counts when labelled


def test_removing_everything():
    q = scores([M] * 10 + [U])
    assert (q.sa, q.da, q.aa, q.pr, q.rr) == (0, 1, 0, 0, 1)
    assert q.f1 == 0


def test_a_known_mix():
    # static: keep 4 of 6, losing both points of one voxel -> SA 2/3, PR 2/3
    # dynamic: remove 3 of 4, one point of one voxel stays -> DA 3/4, RR 1 - 1/2
    q = scores([S, S, S, S, M, M, M, S, M, M, U])
    assert q.sa == pytest.approx(4 / 6) and q.da == pytest.approx(3 / 4)
    assert q.aa == pytest.approx(math.sqrt(4 / 6 * 3 / 4))
    assert q.pr == pytest.approx(2 / 3) and q.rr == pytest.approx(0.5)
    assert q.f1 == pytest.approx(2 * (2 / 3) * 0.5 / (2 / 3 + 0.5))
    assert (q + q).sa == pytest.approx(q.sa)  # pooled counts


def test_an_unknown_label_value_is_an_error():
    with pytest.raises(MapEvalError, match="label value 30"):
        scores([S] * 10 + [30])


def test_ghosts_are_points_on_dynamic_truth_away_from_static_truth():
    static = np.unique(voxel_keys(np.array([[0.1, 0.1, 0.1]]), 0.2))
    dynamic = np.unique(voxel_keys(np.array([[0.3, 0.1, 0.1], [2.1, 0.1, 0.1]]), 0.2))
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.1, 0.1], [2.1, 0.1, 0.1], [5.0, 5.0, 5.0]])
    # on static; on dynamic next to static; a ghost; on nothing
    assert ghost_mask(pts, static, dynamic, 0.2).tolist() == [False, False, True, False]


# -- on a recording -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("evalmap") / "sim"
    record(tiny_scenario(duration_s=0.3, camera=False, beams=16, columns=360), out, progress=False)
    return out


def truth_labels(sim, k: int) -> np.ndarray:
    return read_labels(label_path(sim / "ground_truth" / "labels", k))


def write_run(sim, out, kind: str) -> None:
    """An output folder whose labels are the truth ('perfect') or all static ('nothing')."""
    n = len(list((sim / "ground_truth" / "labels").glob("*.label")))
    for k in range(n):
        dyn = (truth_labels(sim, k) >> 16) != 0
        write_labels(label_path(out / "labels", k), np.where(dyn & (kind == "perfect"), MOVING, STATIC))
    write_tum(out / "poses_tum.txt", read_tum(sim / "ground_truth" / "lidar_poses_tum.txt"))


def test_evaluate_a_perfect_and_an_empty_cleaning(sim, tmp_path):
    assert any(((truth_labels(sim, k) >> 16) != 0).any() for k in range(3))  # actors were hit
    write_run(sim, tmp_path / "perfect", "perfect")
    q = evaluate_map(sim, tmp_path / "perfect")
    assert (q.sa, q.da, q.pr, q.rr) == (1, 1, 1, 1) and q.sweeps == 3 and q.ghosts is None
    write_run(sim, tmp_path / "nothing", "nothing")
    q = evaluate_map(sim, tmp_path / "nothing")
    assert (q.sa, q.da, q.pr, q.rr) == (1, 0, 1, 0)


def test_ghosts_of_a_map_in_a_shifted_frame_are_found_after_alignment(sim, tmp_path):
    sweeps = list(iter_truth_sweeps(sim))
    pts = np.concatenate([s.points_map for s in sweeps])
    dyn = np.concatenate([s.instance for s in sweeps]) != 0
    static_keys, dyn_keys = np.unique(voxel_keys(pts[~dyn], 0.2)), np.unique(voxel_keys(pts[dyn], 0.2))
    ghost = pts[dyn][ghost_mask(pts[dyn], static_keys, dyn_keys, 0.2)][:1]  # an actor's point in the open
    assert len(ghost) == 1
    out = tmp_path / "run"
    write_run(sim, out, "perfect")
    write_pcd(out / "static_map.pcd", np.vstack([ghost, pts[~dyn][:99]]))
    q = evaluate_map(sim, out)
    assert q.has_map and q.map_points == 100 and q.ghost_points == 1 and q.ghosts == 0.01
    # the estimate (poses and map) in a frame shifted by 10 m: aligned back before scoring
    gt = read_tum(sim / "ground_truth" / "lidar_poses_tum.txt")
    gt.poses[:, :3, 3] += [10.0, 0.0, 0.0]
    write_tum(out / "poses_tum.txt", gt)
    write_pcd(out / "static_map.pcd", np.vstack([ghost, pts[~dyn][:99]]) + [10.0, 0.0, 0.0])
    assert evaluate_map(sim, out).ghost_points == 1


def test_cli_scores_and_one_line_errors(sim, tmp_path, capsys):
    out = tmp_path / "run"
    write_run(sim, out, "perfect")
    assert main(["eval", "map", str(sim), str(out), "--json", str(tmp_path / "q.json")]) == 0
    assert "PR 100.000 %" in capsys.readouterr().out and (tmp_path / "q.json").is_file()

    def error(*args) -> str:
        assert main(["eval", "map", *map(str, args)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        return err

    assert "no labels/ folder" in error(sim, tmp_path / "empty")
    assert "no ground_truth folder" in error(tmp_path, out)
    bare = tmp_path / "bare"
    shutil.copytree(sim / "bag", bare / "bag")
    (bare / "ground_truth").mkdir()
    assert "needs lidar_poses_tum.txt and labels/" in error(bare, out)
    write_labels(label_path(out / "labels", 1), np.full(5, STATIC, np.uint32))
    assert "5 labels for a cloud of" in error(sim, out)


def test_key_set_merges_in_growing_batches_to_the_same_set(monkeypatch):
    from rugslam.eval import map_quality

    monkeypatch.setattr(map_quality._KeySet, "MIN_PENDING", 100)
    rng = np.random.default_rng(3)
    parts = [rng.integers(0, 5000, rng.integers(1, 400)) for _ in range(200)]
    keys = map_quality._KeySet()
    for p in parts:
        keys.add(p)
    assert np.array_equal(keys.merge(), np.unique(np.concatenate(parts)))
