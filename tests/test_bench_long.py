"""tools/bench_long.py: `rugslam map` sampled on an existing recording (nothing re-simulated)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

from conftest import REPO
from odometry_sim import small_recording


def test_bench_long_maps_an_existing_recording_and_samples_both_cpu_clocks(tmp_path_factory, tmp_path):
    recording = small_recording(tmp_path_factory)
    before = sorted(p.relative_to(recording) for p in recording.rglob("*"))
    argv = [sys.executable, str(REPO / "tools" / "bench_long.py"), "--recording", str(recording),
            "--work", str(tmp_path), "--max-frames", "20", "--interval", "0.2", "--tag", "t",
            "--config", str(REPO / "tools" / "configs" / "rebuild_cells.yaml")]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    name = f"long_{recording.name}_20f_t"
    assert "20 sweeps" in done.stdout and "main thread alone" in done.stdout
    rows = list(csv.DictReader((tmp_path / f"{name}.csv").open()))
    assert rows and list(rows[0])[-1] == "main_cpu_s"
    for row in rows:  # the main thread is one of the process's threads: never more CPU than all
        assert float(row["main_cpu_s"]) <= float(row["cpu_s"]) + 0.02
    assert math.isfinite(float(rows[-1]["main_cpu_s"])) and float(rows[-1]["main_cpu_s"]) > 0
    assert (tmp_path / f"{name}.png").stat().st_size > 0
    assert (tmp_path / f"{name}_map" / "timing.csv").read_text().count("\n") == 21  # header + 20 sweeps
    assert sorted(p.relative_to(recording) for p in recording.rglob("*")) == before  # read only
    assert "map_rebuild_cell_m: 2.0" in (tmp_path / f"{name}_map" / "config.yaml").read_text()  # the overlay


def test_bench_long_refuses_a_folder_without_a_bag(tmp_path):
    argv = [sys.executable, str(REPO / "tools" / "bench_long.py"), "--recording", str(tmp_path)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "no bag/ in it" in done.stderr
