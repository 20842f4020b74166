"""tools/tune_tracking_sim.py: its grid of per-class settings and how it applies them."""

from __future__ import annotations

import sys

import pytest
from conftest import REPO

from rugslam.config import Config

sys.path.insert(0, str(REPO / "tools"))
import tune_tracking_sim  # noqa: E402


def test_the_grid_is_every_combination_with_yaml_values():
    grid = tune_tracking_sim.parse_grid(["report_min_score=null,0.8", "min_hits=3,4"])
    assert grid == [
        {"report_min_score": None, "min_hits": 3},
        {"report_min_score": None, "min_hits": 4},
        {"report_min_score": 0.8, "min_hits": 3},
        {"report_min_score": 0.8, "min_hits": 4},
    ]
    assert tune_tracking_sim.parse_grid([]) == [{}]
    with pytest.raises(SystemExit, match="key=v1,v2"):
        tune_tracking_sim.parse_grid(["min_hits"])


def test_settings_go_to_the_named_classes_only():
    base = Config()
    cfg = tune_tracking_sim.with_settings(base, ["person", "trolley"], {"max_coast": 8, "min_hits": 2})
    for name in ("person", "trolley"):
        entry = cfg.tracking.classes[name]
        assert entry.max_coast == 8 and entry.min_hits == 2
        assert entry.gate_3d_b_m == base.tracking.classes[name].gate_3d_b_m  # the rest is kept
    assert cfg.tracking.classes["car"] == base.tracking.classes["car"]
    assert base.tracking.classes["person"].max_coast == 5  # the base is not changed
