"""Training windows from rugslam's own runs (rugslam.objects.prediction.run_windows): a run's
predictor inputs paired with the truth's futures, in the truth's frame, and its futures replayed
and scored as `rugslam eval run` scores futures.csv."""

from __future__ import annotations

import numpy as np
import pytest
from odometry_sim import small_recording

from rugslam.config import PredictionConfig
from rugslam.objects.detection.sim_truth import read_truth
from rugslam.objects.prediction.predictor import Predictor
from rugslam.objects.prediction.run_windows import (
    RunInputs,
    RunWindowsError,
    record_run,
    replay_futures,
    run_windows,
    score_replay,
)
from rugslam.objects.prediction.track_futures import TrackFutures
from rugslam.results import FutureTable
from rugslam.types import TrackReport, Trajectory

P, F = 10, 20  # 1 s past, 2 s future at 10 Hz: the 8 s recording has windows of it
ID_OFFSET = 100  # the run's track ids are not the truth's


def _rigid(yaw: float, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = t
    return T


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return small_recording(tmp_path_factory)


@pytest.fixture(scope="module")
def oracle(recording):
    """A run that tracked every actor exactly, in a map frame turned and shifted from the truth's:
    (its inputs, the map -> truth transform)."""
    truth = read_truth(recording / "ground_truth")
    T_truth_map = _rigid(0.4, np.array([3.0, -2.0, 0.5]))
    T_map_truth = np.linalg.inv(T_truth_map)
    o = truth.objects
    reports, inputs = [], {}
    for k, stamp in enumerate(truth.stamps_ns.tolist()):
        rows = np.flatnonzero(o.frame == k)
        boxes = o.boxes[rows].copy()
        boxes[:, :3] = boxes[:, :3] @ T_map_truth[:3, :3].T + T_map_truth[:3, 3]
        ids = o.ids[rows] + ID_OFFSET
        reports.append(TrackReport(stamp, ids, boxes, np.zeros((len(rows), 3)), np.ones(len(rows)),
                                   o.classes[rows], np.full((len(rows), 4), np.nan)))  # fmt: skip
        for gid in o.ids[rows].tolist():
            seen = np.flatnonzero((o.ids == gid) & (o.frame <= k))
            seen = seen[np.argsort(o.frame[seen])]
            inputs[(stamp, gid + ID_OFFSET)] = o.boxes[seen, :3] @ T_map_truth[:3, :3].T + T_map_truth[:3, 3]
    poses = np.einsum("ij,njk->nik", T_map_truth, truth.T_map_lidar)
    return RunInputs(reports, inputs, Trajectory(truth.stamps_ns, poses), 10.0), T_truth_map


def test_windows_are_the_truth_in_the_truths_frame(oracle, recording):
    run, _ = oracle
    w = run_windows(run, recording, P, F, source=2)
    truth = read_truth(recording / "ground_truth").objects
    assert len(w) > 50 and set(w.source.tolist()) == {2}
    assert w.past.shape[1:] == (P, 3) and w.future.shape[1:] == (F, 3)
    for n in np.random.default_rng(0).choice(len(w), 10, replace=False):
        gid, k = w.track_id[n] - ID_OFFSET, w.frame[n]
        rows = np.flatnonzero(truth.ids == gid)
        rows = rows[np.argsort(truth.frame[rows])]
        frames = truth.frame[rows]
        past = truth.boxes[rows[(frames > k - P) & (frames <= k)], :3]
        future = truth.boxes[rows[(frames > k) & (frames <= k + F)], :3]
        np.testing.assert_allclose(w.past[n], past, atol=1e-6)  # the alignment undid the shift
        np.testing.assert_allclose(w.future[n, :, :2], future[:, :2], atol=1e-6)
        # the height: the track's own plus the truth's change (here both are the truth's)
        np.testing.assert_allclose(w.future[n, :, 2], future[:, 2], atol=1e-6)


def test_short_histories_give_no_window(oracle, recording):
    run, _ = oracle
    long_enough = run_windows(run, recording, P, F)
    assert len(run_windows(run, recording, 60, F)) < len(long_enough)
    assert len(run_windows(run, recording, 200, F)) == 0  # the recording is 8 s


def test_inputs_round_trip_through_npz(oracle, tmp_path):
    run, _ = oracle
    run.save(tmp_path / "run.npz")
    back = RunInputs.load(tmp_path / "run.npz")
    assert back.hz == run.hz and back.inputs.keys() == run.inputs.keys()
    key = next(iter(run.inputs))
    np.testing.assert_array_equal(back.inputs[key], run.inputs[key])
    np.testing.assert_array_equal(back.trajectory.poses, run.trajectory.poses)
    assert [len(r.ids) for r in back.reports] == [len(r.ids) for r in run.reports]
    np.testing.assert_array_equal(back.reports[30].boxes, run.reports[30].boxes)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(RunWindowsError, match="not a recorded run"):
        RunInputs.load(tmp_path / "bad.npz")


def test_replayed_futures_are_scored_like_futures_csv(oracle, recording):
    run, T_truth_map = oracle
    kf = Predictor.from_config(PredictionConfig(model_dir=None, future_steps=F))
    made = replay_futures(run, kf)
    assert len(made) == len(run.inputs) and made.positions.shape[1] == F
    key = (int(made.stamps_ns[7]), int(made.track_ids[7]))
    direct = kf.predict([run.inputs[key]], [key[1]], k=1).selected[0]
    np.testing.assert_allclose(made.positions[7], direct, atol=1e-5)  # float32 as in a run
    kf_score = score_replay(run, recording, made)
    assert kf_score.scored > 50 and kf_score.ade["2s"] > 0.01
    # the truth's own future, in the run's map frame, scores zero
    w = run_windows(run, recording, 1, F)
    T_map_truth = np.linalg.inv(T_truth_map)
    stamps = run.trajectory.stamps_ns[w.frame]
    positions = w.future @ T_map_truth[:3, :3].T + T_map_truth[:3, 3]
    order = np.lexsort((w.track_id, stamps))
    perfect = FutureTable(stamps[order], w.track_id[order], made.offsets_ns, positions[order])
    s = score_replay(run, recording, perfect)
    assert s.scored == kf_score.scored and s.fde["2s"] < 1e-6


def test_track_futures_records_what_it_predicts():
    futures = TrackFutures(PredictionConfig(model_dir=None))
    futures.inputs = []
    for k in range(5):
        box = np.array([[0.1 * k, 0.0, 0.9, 0.0, 0.6, 0.35, 1.75]])
        rep = TrackReport(k * 100_000_000, np.array([4]), box, np.zeros((1, 3)), np.ones(1),
                          np.ones(1, np.int64), np.full((1, 4), np.nan))  # fmt: skip
        futures.update(rep)
    stamp, ids, histories = futures.inputs[-1]
    assert stamp == 400_000_000 and ids == [4] and histories[0].shape == (5, 3)
    np.testing.assert_allclose(histories[0][:, 0], 0.1 * np.arange(5))


def test_record_run_keeps_every_sweep(recording):
    run = record_run(recording / "bag", max_frames=4)
    assert len(run.reports) == len(run.trajectory) == 4 and run.hz == 10.0
    assert all(stamp in run.trajectory.stamps_ns for stamp, _ in run.inputs)


def _circle_reports(steps: int, track_id: int = 9, first: int = 0):
    """A person going round a 2 m circle at 1.5 m/s, 10 Hz: what the shipped memory gets wrong."""
    for k in range(first, first + steps):
        a = 0.75 * k / 10.0
        box = np.array([[2 * np.cos(a), 2 * np.sin(a), 0.9, a + np.pi / 2, 0.6, 0.35, 1.75]])
        yield TrackReport(k * 100_000_000, np.array([track_id]), box, np.zeros((1, 3)), np.ones(1),
                          np.ones(1, np.int64), np.full((1, 4), np.nan))  # fmt: skip


def _end(k: int) -> TrackReport:
    return TrackReport(k * 100_000_000, np.zeros(0, np.int64), np.zeros((0, 7)), np.zeros((0, 3)),
                       np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 4)))  # fmt: skip


@pytest.mark.parametrize("online", [False, True])
def test_a_finished_track_is_written_into_the_memory_only_online(online):
    cfg = PredictionConfig(model_dir="shipped", online_memory=online)
    futures = TrackFutures(cfg)
    before = len(futures.predictor.model.net.memory)
    for rep in _circle_reports(80):
        futures.update(rep)
    assert len(futures.predictor.model.net.memory) == before  # nothing before the track ends
    futures.update(_end(80))
    grown = len(futures.predictor.model.net.memory) - before
    assert grown == futures.written and (grown > 0) == online


def test_replay_writes_online_as_the_run_does():
    cfg = PredictionConfig(model_dir="shipped", online_memory=True)
    futures = TrackFutures(cfg)
    futures.inputs = []
    reports = [*_circle_reports(80), _end(80), *_circle_reports(30, track_id=10, first=81)]
    made = [futures.update(r) for r in reports]
    inputs = {(s, t): h for s, ids, hs in futures.inputs for t, h in zip(ids, hs, strict=True)}
    run = RunInputs(reports, inputs, Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4))), 10.0)
    replayed = replay_futures(run, Predictor.from_config(cfg), online=True)
    last = made[-1].selected[0]  # the second track, read from a memory the first one wrote into
    np.testing.assert_allclose(replayed.positions[-1], last, atol=1e-5)
    offline = replay_futures(run, Predictor.from_config(cfg), online=False)
    assert np.abs(offline.positions[-1] - last).max() > 1e-4
