"""The incremental voxel map: exact centroids, box deletion, linear inserts, bounded memory."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.mapping import voxel_hash
from rugslam.mapping.static_map import StaticMap, group_by_voxel, points_in_boxes
from rugslam.mapping.voxel_hash import VoxelHash
from rugslam.mapping.voxel_map import VoxelMap


def brute_centroids(points: np.ndarray, voxel_m: float) -> np.ndarray:
    ijk, inv = np.unique(np.floor(points / voxel_m).astype(np.int64), axis=0, return_inverse=True)
    inv = inv.ravel()
    sums = np.stack([np.bincount(inv, points[:, a]) for a in range(3)], 1)
    return sums / np.bincount(inv)[:, None]


def sorted_rows(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort(a.T[::-1])]


def test_hash_matches_a_dict_under_inserts_and_deletes():
    rng = np.random.default_rng(1)
    table, ref = VoxelHash(16), {}
    for step in range(60):
        keys = np.unique(rng.integers(0, 20_000, 1500))
        slots = table.lookup(keys)
        new = keys[slots < 0]
        for k, s in zip(new.tolist(), table.insert(new).tolist(), strict=True):
            ref[k] = s
        if step % 5 == 0:
            gone = rng.integers(0, 20_000, 400)
            table.delete(gone)
            for k in gone.tolist():
                ref.pop(k, None)
        probe = rng.integers(0, 20_000, 3000)
        assert table.lookup(probe).tolist() == [ref.get(k, -1) for k in probe.tolist()]
        assert len(table) == len(ref)
    live = list(ref.values())
    assert len(set(live)) == len(live)  # slots are distinct
    assert table.slot_capacity <= len(ref) + 3000  # deleted slots were reused


def test_centroids_are_exact_and_accumulate_over_adds():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, (5000, 3))
    grid = VoxelMap(0.5)  # the old name still works: add, points, len
    grid.add(pts[:2000])
    grid.add(pts[2000:])
    grid.add(np.array([[np.nan, 0.0, 0.0]]))  # skipped
    expected = brute_centroids(pts, 0.5)
    assert len(grid) == len(expected)
    np.testing.assert_allclose(sorted_rows(grid.points), sorted_rows(expected), atol=1e-12)
    # each voxel's row is one cache line, also after the block grew (see static_map._grown_block)
    assert grid._block.shape[1] * grid._block.itemsize == 64 and grid._block.ctypes.data % 64 == 0
    grid.add(rng.uniform(20, 60, (20000, 3)))
    assert grid._block.ctypes.data % 64 == 0 and grid._block.flags.c_contiguous


def test_intensity_and_raw_layer():
    m = StaticMap(1.0, keep_raw=True)
    pts = np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [5.5, 0.5, 0.5]])
    m.add(pts, intensity=np.array([10.0, 20.0, 30.0]))
    assert sorted(m.intensities.tolist()) == [15.0, 30.0]
    assert m.remove_box(np.array([5.5, 0.5, 0.5, 0.0, 1.0, 1.0, 1.0])) == 1
    assert len(m) == 1 and len(m.points) == 1
    assert len(m.raw_points) == 2  # the raw layer keeps what the clean one dropped


def test_remove_box_deletes_exactly_the_voxels_inside_an_oriented_box():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-3, 3, (20000, 3))
    m = StaticMap(0.2)
    m.add(pts)
    box = np.array([0.5, -0.3, 0.0, 0.7, 2.0, 1.0, 1.5])  # yawed 0.7 rad
    before = m.points
    inside = points_in_boxes(before, box, 0.1, 0.1)
    assert m.remove_box(box, margin_m=0.1, floor_margin_m=0.1) == int(inside.sum()) > 0
    np.testing.assert_allclose(sorted_rows(m.points), sorted_rows(before[~inside]))
    m.add(pts)  # re-observed: the voxels come back
    assert len(m) == len(before)


def test_insert_work_is_linear_in_the_sweep_not_the_map(monkeypatch):
    """Count the keys hashed (lookups, inserts, rehashes): per sweep they follow the sweep's
    voxels, not the map's size, while the map grows 30-fold (no whole-map re-sort)."""
    probed = {"n": 0}
    real = VoxelHash._hash

    def counting(self, keys):
        probed["n"] += len(keys)
        return real(self, keys)

    monkeypatch.setattr(VoxelHash, "_hash", counting)
    rng = np.random.default_rng(3)
    m = StaticMap(0.2)
    per_sweep = []
    for k in range(30):  # each "sweep": 5000 points in a fresh 20 m strip, the map grows
        pts = rng.uniform([20 * k, 0, 0], [20 * k + 20, 20, 1], (5000, 3))
        start = probed["n"]
        m.add(pts)
        per_sweep.append(probed["n"] - start)
    # the hashed keys per sweep never exceed the sweep's voxels times a constant (growth rehashes
    # are amortised: doubling means at most 2x the live voxels over the whole run)
    sweep_voxels = 5000
    total = sum(per_sweep)
    assert total <= 30 * sweep_voxels * 2 + 4 * len(m)
    assert max(per_sweep[-5:]) <= 2 * sweep_voxels + 4 * len(m)


def test_probe_chains_stay_short():
    """Average probes per lookup stay near 1.5 at load <= 1/2, however large the table."""
    rng = np.random.default_rng(4)
    table = VoxelHash()
    for n in (10_000, 100_000, 400_000):
        keys = np.unique(rng.integers(0, 1 << 62, n))
        table.insert(keys[~np.isin(keys, table.items()[0])])
        steps = probe_steps(table, keys[:5000])
        assert steps / 5000 < 2.5


def probe_steps(table: VoxelHash, keys: np.ndarray) -> int:
    pos = table._hash(keys)
    steps, todo = 0, np.arange(len(keys))
    while todo.size:
        steps += len(todo)
        stored = table._keys[pos]
        go_on = (stored != keys[todo]) & (stored != voxel_hash.EMPTY)
        todo, pos = todo[go_on], (pos[go_on] + 1) & table._mask
    return steps


def test_memory_is_bounded_by_the_area_not_the_sweeps():
    rng = np.random.default_rng(5)
    m = StaticMap(0.2, keep_raw=True)
    centres = (np.floor(rng.uniform(0, 10, (20000, 3)) * [1, 1, 0.1] / 0.2) + 0.5) * 0.2

    def sweep():  # the same place seen again: new returns, same voxels
        return centres + rng.uniform(-0.09, 0.09, centres.shape)

    m.add(sweep())
    size, voxels = m.nbytes, len(m)
    for _ in range(50):
        m.add(sweep())
    assert m.nbytes == size
    assert len(m) == voxels


def test_group_by_voxel_members():
    pts = np.array([[0.05, 0, 0], [0.5, 0, 0], [0.06, 0, 0], [0.9, 0.9, 0.9]])
    g = group_by_voxel(pts, 0.2)
    assert len(g) == 3
    assert g.inverse[0] == g.inverse[2] != g.inverse[1]
    assert sorted(g.members(np.array([g.inverse[0]])).tolist()) == [0, 2]
    np.testing.assert_allclose(g.sums(pts)[g.inverse[0]], [0.11, 0, 0])


def test_bad_voxel_size():
    with pytest.raises(ValueError):
        StaticMap(0.0)


@pytest.mark.parametrize("scale", [1.0, 6000.0])  # +-180 km: too wide for packed keys (the argsort path)
def test_group_by_voxel_matches_the_keys_one_by_one(scale):
    from rugslam.geometry import voxel_keys

    rng = np.random.default_rng(7)
    pts = rng.uniform(-30, 30, (20000, 3)) * [scale, scale, 1]
    pts[:500] = pts[500:1000]  # repeated points share a voxel
    g = group_by_voxel(pts, 0.2)
    keys = voxel_keys(pts, 0.2)
    assert np.array_equal(g.keys, np.unique(keys))  # sorted, distinct, the same encoding
    assert np.array_equal(g.keys[g.inverse], keys)  # each point's own voxel
    assert np.array_equal(np.sort(keys[g.order]), keys[g.order])  # order walks the voxels
    assert g.counts.sum() == len(pts) and np.array_equal(np.diff(g.starts), g.counts)


def test_voxel_history_first_sweep_and_sweeps_seen():
    m = StaticMap(0.2, keep_raw=True)
    a, b = np.array([[0.1, 0.1, 0.1]]), np.array([[5.1, 0.1, 0.1]])
    m.add(a, sweep=3)
    m.add(np.vstack([a, b]), sweep=7)
    first, seen = m.history_at(m.slots_of(voxel_keys_of(np.vstack([a, b, [[9.0, 9.0, 9.0]]]))))
    assert first.tolist() == [3, 7, -1] and seen.tolist() == [2, 1, 0]


def voxel_keys_of(points):
    from rugslam.geometry import voxel_keys

    return voxel_keys(points, 0.2)


def test_points_in_any_box_is_the_union_of_the_single_box_tests():
    from rugslam.geometry import points_in_any_box

    rng = np.random.default_rng(3)
    pts = rng.uniform(-6, 6, (4000, 3))
    boxes = np.array([[1.0, 2.0, 0.0, 0.4, 0.8, 0.6, 1.8], [-3.0, -1.0, 0.5, -1.2, 1.2, 0.7, 1.0]])
    union = points_in_boxes(pts, boxes[0], 0.3, 0.3) | points_in_boxes(pts, boxes[1], 0.3, 0.3)
    got = points_in_any_box(pts, boxes, 0.3)
    assert np.array_equal(got, union) and 0 < got.sum() < len(pts)
    assert not points_in_any_box(pts, np.zeros((0, 7)), 0.3).any()
