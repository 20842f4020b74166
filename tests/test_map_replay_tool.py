"""tools/map_replay.py: a capture of a short run replays to the run's own labels, the same every time."""

from __future__ import annotations

import sys

import numpy as np
from conftest import REPO
from odometry_sim import small_recording

from rugslam.config import MappingConfig
from rugslam.io.labels import label_path, read_labels

SWEEPS = 8


def test_replay_is_deterministic_and_matches_the_run(tmp_path_factory, tmp_path):
    sys.path.insert(0, str(REPO / "tools"))
    import map_replay

    cap = tmp_path / "cap"
    assert map_replay.capture(small_recording(tmp_path_factory), cap, SWEEPS) == SWEEPS
    cfg = MappingConfig()
    first = map_replay.replay(cap, tmp_path / "out", cfg, 0.2)
    second = map_replay.fastest(cap, None, cfg, 0.2, repeat=2)
    assert sorted(first.labels) == list(range(SWEEPS))
    assert map_replay.digest(first) == map_replay.digest(second)
    # the replay decides as the whole run did (the capture's float32 points round no label here)
    for i, lab in first.labels.items():
        assert np.array_equal(read_labels(label_path(cap / "run" / "labels", i)), lab), i
        assert np.array_equal(read_labels(label_path(tmp_path / "out" / "labels", i)), lab), i
    # the timing covers every call: SWEEPS add_sweep calls and finish, which commits them all here
    assert len(first.call_ms) == SWEEPS + 1 and first.committed[-1] == SWEEPS
    assert first.mean_ms > 0 and first.median_ms > 0
    text = map_replay.summary(first, digests=True)
    assert f"{SWEEPS} sweeps, mapper CPU ms per sweep: median" in text
    assert "sha256: labels " in text and "per stage" in text
    # the work behind the times: the sweeps' valid points, as many as the run labelled used
    used = np.mean([(lab != 0).sum() for lab in first.labels.values()])
    assert f"per sweep (mean): {used:.0f} valid points" in text
