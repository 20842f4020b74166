"""tools/profile_pipeline.py: the per-stage CPU profile of the odometry, kept in step with it."""

from __future__ import annotations

import sys

from conftest import REPO
from odometry_sim import small_recording

from rugslam.config import Config


def test_profile_times_every_odometry_stage(tmp_path_factory):
    sys.path.insert(0, str(REPO / "tools"))
    from profile_pipeline import profile

    text = profile(small_recording(tmp_path_factory), Config(), objects=False, max_frames=12, cprofile=0)
    assert "12 sweeps, odometry alone" in text
    # a probe whose function was renamed or moved is listed here instead of timed
    missing = text.partition("not probed (not found):")[2]
    assert "rugslam.slam" not in missing, missing
    rows = text.replace("&nbsp;", "")
    for stage in (
        "estimate",
        "source downsample (reading thread)",
        "register + verify",
        "commit",
        "small_gicp.align",
    ):
        assert f"| {stage} | " in rows, stage


def test_profile_reports_the_mappers_own_time(tmp_path_factory):
    """With --objects the mapper's CPU per sweep is timed in its worker thread (the clean row is
    only the hand-over there) and printed as median and mean."""
    sys.path.insert(0, str(REPO / "tools"))
    from profile_pipeline import profile

    text = profile(small_recording(tmp_path_factory), Config(), objects=True, max_frames=12, cprofile=0)
    assert "rugslam.mapping" not in text.partition("not probed (not found):")[2]
    head = "mapper (removal + map update, its worker thread)"
    line = next(t for t in text.splitlines() if t.startswith(head))
    assert "over 12 sweeps" in line
    median = float(line.split("median ")[1].split(",")[0])
    mean = float(line.split("mean ")[1])
    assert median > 0 and mean > 0
    assert "| mapper: removal + map update (its own thread) | 12 |" in text.replace("&nbsp;", " ")
