"""The Results API on a short `rugslam map` run: read back from its folder and in memory, the
same answers; every query checked against the files; bad folders as one ResultsError line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from mapped_run import SWEEPS, small_run

from rugslam.io.labels import MOVING, read_labels
from rugslam.io.poses import read_tum
from rugslam.outputs import RUN_FILES
from rugslam.results import LOADED_FILES, Results, ResultsError, read_futures
from rugslam.types import NS_PER_S, TrackedObject, TrackFuture

#: The README's Results API example (the lead's README carries it; this copy runs when it does not)
EXAMPLE = '''
import rugslam
from rugslam.types import class_name

results = rugslam.Results.load("out/demo/map")  # a `rugslam map out/demo/bag -o out/demo/map` run
t = int(results.trajectory.stamps_ns[30])  # a sweep's start, int64 ns
print(results.pose_at(t + 30_000_000))  # 4x4 T_map_lidar, 30 ms later
for obj in results.objects_at(t):  # the confirmed tracks at the sweep nearest t, in map
    history = results.track(obj.track_id)  # that track at every sweep that reported it
    future = results.future(obj.track_id, t)  # its prediction made at t: every 0.1 s up to 4 s
    print(obj.track_id, class_name(obj.class_id), obj.box.center, obj.velocity,
          len(history), future.positions[-1])
static = results.static_map()  # (M, 3) m, the clean map; raw_map() the map with everything
moving = results.is_dynamic(30)  # bool per point of sweep 30, in the bag's point order
print(f"{len(static)} map points, {moving.sum()} of {len(moving)} points of sweep 30 moving")
'''


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return small_run(tmp_path_factory)[1]


@pytest.fixture(scope="module")
def loaded(run):
    return Results.load(run.output)


def _busiest_sweep(results: Results) -> int:
    return int(np.argmax([len(r.ids) for r in results.tracks]))


def test_loaded_files_are_what_a_run_writes():
    assert set(LOADED_FILES) <= set(RUN_FILES)


def test_load_reads_poses_maps_and_summary(run, loaded):
    gt_stamps = read_tum(run.output / "poses_tum.txt").stamps_ns
    assert len(loaded) == SWEEPS and np.array_equal(loaded.trajectory.stamps_ns, gt_stamps)
    assert loaded.trajectory.stamps_ns.dtype == np.int64
    assert np.allclose(loaded.trajectory.poses, run.results.trajectory.poses, atol=1e-6)
    assert loaded.summary["sweeps"] == SWEEPS and loaded.output_dir == run.output
    assert loaded.static_map().shape == (len(run.results.static_map()), 3)
    assert np.allclose(loaded.raw_map(), run.results.raw_map(), atol=1e-4)  # float32 in the PCD
    stamps, poses = loaded.trajectory.stamps_ns, loaded.trajectory.poses
    assert np.allclose(loaded.pose_at(int(stamps[10])), poses[10])
    middle = loaded.pose_at(int(stamps[10] + stamps[11]) // 2)  # between sweep starts: interpolated
    assert middle.shape == (4, 4) and np.allclose(middle[:3, 3], (poses[10, :3, 3] + poses[11, :3, 3]) / 2)


def test_objects_at_is_the_sweeps_tracks_read_back_or_in_memory(run, loaded):
    k = _busiest_sweep(run.results)
    memory = run.results.tracks[k]
    assert len(memory.ids) > 0, "the small run should track something"
    t = int(loaded.trajectory.stamps_ns[k])
    for query in (t, t + 40_000_000, t - 40_000_000):  # nearest sweep start, either side
        objects = loaded.objects_at(query)
        assert all(isinstance(o, TrackedObject) for o in objects)
        assert [o.track_id for o in objects] == memory.ids.tolist()
    objects = loaded.objects_at(t)
    same = run.results.objects_at(t)
    assert [o.class_id for o in objects] == memory.classes.tolist() == [o.class_id for o in same]
    # the tracking / coasting state round-trips through tracks.csv's state column
    for mem, back in zip(run.results.tracks, loaded.tracks, strict=True):
        assert back.states() == mem.states()
    for o, box, v in zip(objects, memory.boxes, memory.velocities, strict=True):
        assert o.stamp_ns == t
        assert np.allclose(o.box.as_row(), box, atol=2e-3)  # tracks.csv keeps mm
        assert np.allclose(o.velocity, v, atol=2e-3)


def test_objects_at_outside_the_run_is_one_line(loaded):
    after = int(loaded.trajectory.stamps_ns[-1]) + 5 * NS_PER_S
    with pytest.raises(ResultsError, match="no sweep near") as err:
        loaded.objects_at(after)
    assert "\n" not in str(err.value)


def test_track_is_the_whole_history(run, loaded):
    ids = loaded.track_ids()
    assert np.array_equal(ids, run.results.track_ids()) and len(ids) > 0
    longest = max(ids.tolist(), key=lambda i: sum(int(np.any(r.ids == i)) for r in run.results.tracks))
    history = loaded.track(longest)
    expected = [r.stamp_ns for r in run.results.tracks if np.any(r.ids == longest)]
    assert [o.stamp_ns for o in history] == expected and len(history) >= 3
    assert all(o.track_id == longest for o in history)
    in_memory = run.results.track(longest)
    assert np.allclose([o.box.center for o in history], [o.box.center for o in in_memory], atol=2e-3)
    with pytest.raises(ResultsError, match=r"no track 987654"):
        loaded.track(987654)


def test_future_is_the_prediction_made_then(run, loaded):
    k = _busiest_sweep(run.results)
    t = int(loaded.trajectory.stamps_ns[k])
    track_id = int(run.results.tracks[k].ids[0])
    future = loaded.future(track_id, t)
    assert isinstance(future, TrackFuture) and future.stamp_ns == t and future.track_id == track_id
    assert future.stamps_ns.dtype == np.int64
    assert np.array_equal(future.stamps_ns - t, np.arange(1, 41) * 100_000_000)  # every 0.1 s to 4 s
    # the futures.csv rows of that track at that sweep
    rows = [r.split(",") for r in (run.output / "futures.csv").read_text().splitlines()[1:]]
    mine = np.array([[float(v) for v in r[3:]] for r in rows if int(r[0]) == t and int(r[1]) == track_id])
    assert np.allclose(future.positions, mine)
    memory = run.results.future(track_id, t)
    assert np.array_equal(memory.stamps_ns, future.stamps_ns)
    assert np.allclose(memory.positions, future.positions, atol=2e-3)
    with pytest.raises(ResultsError, match="no track 987654"):
        loaded.future(987654, t)


def test_future_table_reads_every_row(run):
    table = read_futures(run.output / "futures.csv")
    rows = len((run.output / "futures.csv").read_text().splitlines()) - 1
    assert len(table) * len(table.offsets_ns) == rows and table.positions.shape == (len(table), 40, 3)
    assert np.all(np.diff(table.stamps_ns) >= 0)


def test_is_dynamic_is_the_labels(run, loaded):
    for k in (0, SWEEPS // 2, SWEEPS - 1):
        labels = read_labels(run.output / "labels" / f"{k:06d}.label")
        moving = loaded.is_dynamic(k)
        assert moving.dtype == bool and len(moving) == len(labels)
        assert np.array_equal(moving, labels == MOVING)
    assert any(loaded.is_dynamic(k).any() for k in range(SWEEPS))  # the run removed something
    with pytest.raises(ResultsError, match="sweep 40 is not in this run"):
        loaded.is_dynamic(SWEEPS)
    # in memory, labels given to the results answer without the folder
    memory = Results(run.results.trajectory, run.results.keyframes, labels={3: np.array([9, 251, 0])})
    assert memory.is_dynamic(3).tolist() == [False, True, False]
    with pytest.raises(ResultsError, match="keep no labels"):
        memory.is_dynamic(4)


def test_readme_example_runs(run, capsys):
    """The Results API example of the README (or this file's copy of it), on the small run."""
    from conftest import REPO

    blocks = [b.split("```", 1)[0] for b in (REPO / "README.md").read_text().split("```python\n")[1:]]
    code = next((b for b in blocks if "Results.load(" in b), EXAMPLE)
    assert '"out/demo/map"' in code
    exec(compile(code.replace('"out/demo/map"', repr(str(run.output))), "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "[[" in out and "map points" in out


# ---------------------------------------------------------------------------------------
# bad folders


def _copy(run, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(run.output, dst)
    return dst


def _one_line(path, match: str) -> None:
    with pytest.raises(ResultsError, match=match) as err:
        Results.load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_not_a_run_is_one_line(tmp_path):
    _one_line(tmp_path / "missing", "no such folder")
    (tmp_path / "file").write_text("x")
    _one_line(tmp_path / "file", "not a folder")
    (tmp_path / "empty").mkdir()
    _one_line(tmp_path / "empty", "not a rugslam map output")


def test_an_older_run_is_one_line(run, tmp_path):
    old = _copy(run, tmp_path)
    # before the clean map: map.pcd instead of static_map.pcd / raw_map.pcd, no tracks, no summary
    (old / "static_map.pcd").rename(old / "map.pcd")
    for name in ("raw_map.pcd", "tracks.csv", "futures.csv", "summary.json"):
        (old / name).unlink()
    _one_line(old, "older rugslam.*no summary.json, tracks.csv, futures.csv, static_map.pcd, raw_map.pcd")


def test_an_unfinished_run_is_one_line(run, tmp_path):
    killed = _copy(run, tmp_path)  # killed before the end: streamed files, no summary, no manifest
    for name in ("summary.json", "static_map.pcd", "raw_map.pcd", ".rugslam-set.json"):
        (killed / name).unlink()
    _one_line(killed, "an unfinished run, killed or still running")


def test_an_older_summary_is_one_line(run, tmp_path):
    old = _copy(run, tmp_path)
    summary = json.loads((old / "summary.json").read_text())
    del summary["rugslam_version"], summary["config_sha256"]
    (old / "summary.json").write_text(json.dumps(summary))
    _one_line(old, "older rugslam .no rugslam_version, config_sha256")
    (old / "summary.json").write_text("{not json")
    _one_line(old, "not readable JSON")


def test_damaged_files_are_one_line(run, tmp_path):
    bad = _copy(run, tmp_path)
    summary = json.loads((bad / "summary.json").read_text())
    (bad / "summary.json").write_text(json.dumps({**summary, "sweeps": SWEEPS + 5}))
    _one_line(bad, "counts 45 sweeps, poses_tum.txt has 40")
    (bad / "summary.json").write_text(json.dumps(summary))
    text = (bad / "tracks.csv").read_text()
    (bad / "tracks.csv").write_text(text.replace("stamp_ns,track_id", "time,track", 1))
    _one_line(bad, "expected the header")
    lines = text.splitlines()
    (bad / "tracks.csv").write_text("\n".join([lines[0], "123,1,person,tracking,1,2,3"]) + "\n")
    _one_line(bad, "malformed row")
    (bad / "tracks.csv").write_text(text)
    (bad / "futures.csv").write_text("stamp_ns,track_id,horizon_s,x,y,z\n1,2,0.10,a,b,c\n")
    results = Results.load(bad)  # futures are read on first use
    with pytest.raises(ResultsError, match="futures.csv: malformed row"):
        results.future(1, int(results.trajectory.stamps_ns[0]))


def test_class_other_round_trips_through_tracks_csv_names():
    from rugslam.results import _class_id
    from rugslam.types import OTHER_CLASS_ID, SemanticClass, class_name

    for cid in (int(SemanticClass.PERSON), int(SemanticClass.TROLLEY), OTHER_CLASS_ID):
        assert _class_id(class_name(cid)) == cid
    assert class_name(OTHER_CLASS_ID) == "other"  # the report's figure said "unlabeled" before
