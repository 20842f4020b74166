from __future__ import annotations

import csv

import numpy as np
from sim_helpers import tiny_scenario

from rugslam.objects.prediction.data import load_windows, read_track_file
from rugslam.sim.record import record
from rugslam.sim.trajectories import write_trajectories


def test_sim_trajectories_are_the_centres_of_objects_csv(tmp_path):
    scenario = tiny_scenario(duration_s=0.5, camera=False, columns=16, beams=4)
    record(scenario, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "ground_truth" / "objects.csv") as f:
        rows = sorted(
            (int(r["frame"]), int(r["id"]), float(r["x"]), float(r["y"]), float(r["z"]))
            for r in csv.DictReader(f)
        )
    path = write_trajectories(scenario, tmp_path / "tiny.txt")
    tracks = read_track_file(path)
    assert tracks.dim == 3 and tracks.frame_step == 1
    ours = sorted(zip(tracks.frames, tracks.ids, *tracks.xyz.T, strict=True))
    assert len(ours) == len(rows) == 5 * 4  # 5 sweeps at 10 Hz, 4 actors
    truth = np.array(rows)
    assert np.array_equal(np.array(ours)[:, :2], truth[:, :2])
    assert np.allclose(np.array(ours)[:, 2:], truth[:, 2:], atol=2e-6)  # both written to 1 um


def test_sim_trajectories_feed_the_reader_as_3d_windows(tmp_path):
    path = write_trajectories(tiny_scenario(duration_s=3.0), tmp_path / "tiny.txt")
    w = load_windows([path], past=10, future=10)
    assert w.dim == 3 and len(w) == 4 * (30 - 20 + 1)
    speed = np.linalg.norm(np.diff(w.future[..., :2], axis=1), axis=-1) * 10.0  # m/s
    assert speed.max() < 3.0 and speed.mean() > 0.1  # pedestrians and trolleys walk
