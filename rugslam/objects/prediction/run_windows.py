"""Training windows from rugslam's own runs: the histories its predictor saw, the truth's futures.

In ``rugslam map`` the predictor reads the tracker's histories (estimated poses, the sensor
detector's boxes, the landmark smoother's refinement, resampled to 10 Hz), not the exact paths
of the simulator. A network trained on exact paths is then fed inputs it never saw. This module
records, for a simulator recording, what the predictor is given at every sweep and pairs each
history with the future of the object its track follows:

- ``record_run`` runs the whole pipeline (defaults, or the given config) over a bag and keeps
  every sweep's predictor input (``TrackFutures.inputs``), the confirmed tracks and the
  estimated trajectory (``RunInputs``; ``save`` / ``load`` as .npz, no pickles);
- ``run_windows`` moves the run into the truth's frame by the trajectory's SE(3) alignment (the
  one ``rugslam eval run`` scores with), matches tracks to true objects sweep by sweep with the
  same CLEAR matching at 0.5 m the scorer uses, and makes one window per matched track and
  sweep: the last P points of its history, and the matched object's true centres (x-y; the
  height is the track's own plus the truth's change) at the next F steps of the predictor's rate.

The targets are the truth, not the track's own later positions: the truth is what the run's
futures are scored against, it exists across the track's ID switches and ends, and it carries
none of the detector's noise (a target that is noisy teaches the noise). The inputs are the
noisy histories, so the network learns to read them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rugslam.config import Config
from rugslam.errors import RugslamError
from rugslam.objects.prediction.data import Windows
from rugslam.results import FutureTable
from rugslam.types import NS_PER_S, Futures, TrackReport, Trajectory


class RunWindowsError(RugslamError):
    """A recorded run that cannot be read or paired with its recording's truth."""


@dataclass
class RunInputs:
    """What a run's predictor saw, with the tracks and trajectory needed to score it."""

    reports: list[TrackReport]  # every sweep's confirmed tracks, in the run's ``map``
    inputs: dict[tuple[int, int], np.ndarray]  # (stamp ns, track id) -> (L, 3) history, m, at hz
    trajectory: Trajectory  # the run's T_map_lidar per sweep
    hz: float  # the histories' rate

    def save(self, path: str | Path) -> None:
        """One .npz: report rows, history rows (key, point), the trajectory."""
        rep = [
            np.column_stack([
                np.full(len(r.ids), r.stamp_ns, np.float64), r.ids, r.classes, r.boxes, r.velocities, r.scores
            ])
            for r in self.reports
        ]
        keys = list(self.inputs)
        lengths = np.array([len(self.inputs[k]) for k in keys], np.int64)
        np.savez_compressed(
            path,
            sweep_stamps=np.array([r.stamp_ns for r in self.reports], np.int64),
            report_stamps=np.concatenate([np.full(len(r.ids), r.stamp_ns, np.int64) for r in self.reports])
            if self.reports
            else np.zeros(0, np.int64),
            report_rows=np.vstack(rep).reshape(-1, 14) if rep else np.zeros((0, 14)),
            history_keys=np.array(keys, np.int64).reshape(-1, 2),
            history_lengths=lengths,
            history_points=np.vstack([self.inputs[k] for k in keys]) if keys else np.zeros((0, 3)),
            traj_stamps=self.trajectory.stamps_ns,
            traj_poses=self.trajectory.poses,
            hz=np.array(self.hz),
        )

    @staticmethod
    def load(path: str | Path) -> RunInputs:
        """Read what ``save`` wrote; one clear line where the file is not one."""
        try:
            d = np.load(path)
            rows, stamps, sweeps = d["report_rows"], d["report_stamps"], d["sweep_stamps"]
            keys, lengths, points = d["history_keys"], d["history_lengths"], d["history_points"]
            trajectory = Trajectory(d["traj_stamps"], d["traj_poses"])
            hz = float(d["hz"])
        except (OSError, KeyError, ValueError) as exc:
            raise RunWindowsError(f"{path}: not a recorded run's predictor inputs ({exc})") from exc
        reports = []
        for stamp in sweeps.tolist():
            r = rows[stamps == stamp]
            reports.append(
                TrackReport(
                    int(stamp),
                    r[:, 1].astype(np.int64),
                    r[:, 3:10],
                    r[:, 10:13],
                    r[:, 13],
                    r[:, 2].astype(np.int64),
                    np.full((len(r), 4), np.nan),
                )
            )
        ends = np.cumsum(lengths)
        inputs = {
            (int(s), int(t)): points[e - n : e] for (s, t), n, e in zip(keys, lengths, ends, strict=True)
        }
        return RunInputs(reports, inputs, trajectory, hz)


def record_run(bag_path: str | Path, cfg: Config | None = None, max_frames: int | None = None) -> RunInputs:
    """Run the whole pipeline over ``bag_path`` and keep what its predictor is given.

    The pipeline's outputs are not written and its clean map not made (nothing here needs them);
    the predictor's inputs do not depend on the predictor, so any ``prediction`` settings give
    the same histories."""
    from rugslam.io.bag_reader import open_bag
    from rugslam.objects.detection.camera import make_image_detector
    from rugslam.pipeline import Pipeline

    cfg = cfg or Config()
    with open_bag(bag_path) as bag:
        pipeline = Pipeline.from_bag(bag, cfg, image_detector=make_image_detector(cfg.camera))
        if pipeline.predictor is None:
            raise RunWindowsError(f"{bag_path}: the run tracks no objects, so it predicts nothing")
        pipeline.predictor.inputs = []
        # the clean map is not needed (nothing upstream of prediction reads it): its stage, a
        # fifth of a sweep's CPU, is skipped
        pipeline._clean = lambda result: []
        for k, frame in enumerate(pipeline.frames(bag)):
            if max_frames is not None and k >= max_frames:
                break
            pipeline.step(frame)
        inputs = {
            (stamp, tid): h.astype(np.float64)
            for stamp, ids, histories in pipeline.predictor.inputs
            for tid, h in zip(ids, histories, strict=True)
        }
        trajectory = pipeline.odometry.trajectory()
        return RunInputs(list(pipeline.tracks), inputs, trajectory, pipeline.predictor.predictor.hz)


def run_windows(
    run: RunInputs, sim_dir: str | Path, past_steps: int, future_steps: int, source: int = 0
) -> Windows:
    """(past, future) windows of ``run``'s matched tracks, in the truth's frame (see the module
    docstring). ``frame`` is the sweep index, ``track_id`` the run's track id; histories shorter
    than ``past_steps`` (the Kalman filter predicts them alone) and objects whose truth ends
    before the horizon give no window."""
    from rugslam.eval import mot
    from rugslam.eval.run import aligned_reports, matched_sweeps, truth_on
    from rugslam.eval.tracking_sim import PAPER_DIST_M, ground_truth_frames
    from rugslam.eval.trajectory import evaluate
    from rugslam.io.poses import read_tum
    from rugslam.objects.detection.sim_truth import read_truth

    gt_dir = Path(sim_dir) / "ground_truth"
    if not gt_dir.is_dir():
        raise RunWindowsError(f"{sim_dir}: no ground_truth folder (not a `rugslam sim` output)")
    truth = read_truth(gt_dir)
    a = evaluate(run.trajectory, read_tum(gt_dir / "lidar_poses_tum.txt")).alignment
    truth_run = truth_on(truth, matched_sweeps(run.trajectory.stamps_ns, truth.stamps_ns, Path(sim_dir)))
    reports = run.reports
    aligned = aligned_reports(reports, a)
    o = truth.objects
    order = np.lexsort((o.stamp_ns, o.ids))
    ids_sorted, stamps_sorted, centres = o.ids[order], o.stamp_ns[order], o.boxes[order, :3]
    offsets_ns = np.round(np.arange(1, future_steps + 1) * NS_PER_S / run.hz).astype(np.int64)
    state = mot._ClearState()  # the scorer's own matcher: a window's object is the one MOTA matched
    past, future, track_ids, frames = [], [], [], []
    for k, ((gid, gcls, gbox), rep) in enumerate(zip(ground_truth_frames(truth_run), aligned, strict=True)):
        dist = mot.euclidean_distance(gbox[:, :3], rep.boxes[:, :3], PAPER_DIST_M).reshape(len(gid), -1)
        m = mot._match_frame(mot.FrameDistances(gid, rep.ids, dist, gcls, rep.classes), state)
        for i, j in zip(m.rows.tolist(), m.cols.tolist(), strict=True):
            history = run.inputs.get((rep.stamp_ns, int(rep.ids[j])))
            lo, hi = np.searchsorted(ids_sorted, gid[i], "left"), np.searchsorted(ids_sorted, gid[i], "right")
            when = rep.stamp_ns + offsets_ns
            short = history is None or len(history) < past_steps
            if short or hi - lo < 2 or when[-1] > stamps_sorted[hi - 1]:
                continue
            t_obj = (stamps_sorted[lo:hi] - stamps_sorted[lo]).astype(float)
            at = (np.concatenate([[rep.stamp_ns], when]) - stamps_sorted[lo]).astype(float)
            true = np.column_stack([np.interp(at, t_obj, centres[lo:hi, c]) for c in range(3)])
            seen = a.scale * history[-past_steps:] @ a.R.T + a.t
            # Heights: the box centre the detector sees is not the truth's (a person's visible
            # points); only x-y is scored, so the future's height is the track's own plus the
            # truth's change, and the network learns no constant offset.
            true[1:, 2] = seen[-1, 2] + true[1:, 2] - true[0, 2]
            future.append(true[1:])
            past.append(seen)
            track_ids.append(int(rep.ids[j]))
            frames.append(k)
    n = len(past)
    return Windows(
        np.array(past).reshape(n, past_steps, 3),
        np.array(future).reshape(n, future_steps, 3),
        np.array(track_ids, np.int64),
        np.array(frames, np.int64),
        np.full(n, source, np.int64),
        [str(sim_dir)],
    )


def replay_futures(run: RunInputs, predictor, online: bool = False) -> FutureTable:
    """The futures ``predictor`` (a ``Predictor``) makes of ``run``'s recorded inputs, sweep by
    sweep as ``TrackFutures`` asks for them: what futures.csv would hold with it in the run
    (the histories do not depend on the predictor). With ``online``, as a run with
    ``prediction.online_memory``: each track that ends offers its last history to the memory
    (``Predictor.write_memory``, in place: load a fresh model for each replay)."""
    from rugslam.objects.prediction.track_futures import ended_tracks

    rows, before, last_seen = [], [], {}
    for r in run.reports:
        now = [int(t) for t in r.ids]
        if online:
            for t in ended_tracks(before, now):
                if t in last_seen:
                    predictor.write_memory(run.inputs[(last_seen[t], t)])
        before = now
        for t in now:
            if (r.stamp_ns, t) in run.inputs:
                last_seen[t] = r.stamp_ns
        ids = [t for t in now if (r.stamp_ns, t) in run.inputs]
        if not ids:
            continue
        made = predictor.predict([run.inputs[(r.stamp_ns, t)] for t in ids], ids, k=1)
        rows.append(Futures(made.track_ids, made.step_ns, made.selected, made.selected[:, None],
                            made.from_kf, r.stamp_ns))  # fmt: skip
    return FutureTable.from_futures(rows)


def score_replay(run: RunInputs, sim_dir: str | Path, futures: FutureTable):
    """ADE / FDE (``rugslam.eval.run.PredictionScores``) of ``futures`` made in ``run``, scored
    as ``rugslam eval run`` scores futures.csv."""
    from rugslam.eval.run import aligned_reports, matched_sweeps, score_predictions, truth_on
    from rugslam.eval.trajectory import evaluate
    from rugslam.io.poses import read_tum
    from rugslam.objects.detection.sim_truth import read_truth

    gt_dir = Path(sim_dir) / "ground_truth"
    truth = read_truth(gt_dir)
    a = evaluate(run.trajectory, read_tum(gt_dir / "lidar_poses_tum.txt")).alignment
    truth_run = truth_on(truth, matched_sweeps(run.trajectory.stamps_ns, truth.stamps_ns, Path(sim_dir)))
    return score_predictions(truth_run, aligned_reports(run.reports, a), futures, a, truth.objects)
