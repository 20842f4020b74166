"""tools/trace_registration.py: one row per registered sweep, the check's own numbers."""

from __future__ import annotations

import sys

from conftest import REPO
from odometry_sim import small_recording


def test_a_row_per_registered_sweep(tmp_path_factory, capsys):
    sys.path.insert(0, str(REPO / "tools"))
    from trace_registration import main

    recording = small_recording(tmp_path_factory)
    assert main([str(recording / "bag"), "--max-frames", "6"]) == 0
    rows = [r.split(" | ") for r in capsys.readouterr().out.splitlines()[2:]]
    assert [int(r[0].strip("| ")) for r in rows] == [1, 2, 3, 4, 5]  # the first sweep starts the map
    for r in rows:
        assert r[2] == "yes" and 0.9 <= float(r[4]) <= 1.0 and float(r[5]) >= float(r[1])
