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
