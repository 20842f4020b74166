"""report.html: one self-contained page (PNG figures inline, nothing fetched, no script), written
atomically, with the scores when the recording is given; the figures' rasters are right."""

from __future__ import annotations

import base64
import csv
import re
import shutil

import numpy as np
import pytest
from mapped_run import small_run

from rugslam.cli import main
from rugslam.report import REPORT_NAME, write_report
from rugslam.report.figures import Extent, height_raster, removed_points
from rugslam.report.html import pick_moments, read_timing
from rugslam.results import Results, ResultsError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run_copy(tmp_path_factory):
    """A copy of the small run (the report is written into it; other tests read the original)."""
    recording, run = small_run(tmp_path_factory)
    dst = tmp_path_factory.mktemp("report") / "out"
    shutil.copytree(run.output, dst)
    return recording, dst


def _images(page: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


def test_report_is_one_self_contained_page(run_copy):
    _, out = run_copy
    path = write_report(out)
    assert path == out / REPORT_NAME and path.is_file()
    page = path.read_text()
    images = _images(page)
    assert len(images) == 4  # trajectory, maps, tracks, timing
    assert all(img.startswith(PNG_MAGIC) and len(img) > 5000 for img in images)
    assert "<script" not in page and "http://" not in page and "https://" not in page
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing loaded from anywhere
    for heading in ("Trajectory over the static map", "Raw map and clean map", "Tracked objects", "Time per"):
        assert heading in page
    assert "Scores against" not in page  # no recording given
    assert not [p for p in out.iterdir() if p.name.startswith(f".{REPORT_NAME}")]  # no temporaries left


def test_report_with_the_recording_carries_the_scores(run_copy, capsys):
    recording, out = run_copy
    assert main(["eval", "run", str(recording), str(out), "--report"]) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / REPORT_NAME}" in printed
    page = (out / REPORT_NAME).read_text()
    assert "Scores against the simulator" in page and "MOTA (paper, 0.5 m, %)" in page
    assert len(_images(page)) == 4
    ate = re.search(r"ATE RMSE \(m, SE\(3\) aligned\)\s+([0-9.]+)", printed).group(1)
    assert f'<td class="num">{ate}</td>' in page  # the table printed is the table shown


def test_a_run_without_tracks_says_so(run_copy, tmp_path):
    _, out = run_copy
    bare = tmp_path / "bare"
    shutil.copytree(out, bare)
    for name, header in (("tracks.csv", 1), ("futures.csv", 1)):
        lines = (bare / name).read_text().splitlines()[:header]
        (bare / name).write_text("\n".join(lines) + "\n")
    assert pick_moments(Results.load(bare)) == []
    page = write_report(bare).read_text()
    assert "No confirmed tracks in this run" in page and len(_images(page)) == 3


def test_moments_are_sweeps_with_tracks(run_copy):
    _, out = run_copy
    results = Results.load(out)
    picks = pick_moments(results)
    assert 1 <= len(picks) <= 3 and picks == sorted(picks)
    assert all(len(results.objects_at(int(results.trajectory.stamps_ns[k]))) > 0 for k in picks)


def test_tracks_only_in_the_first_tenth_are_still_shown(run_copy, tmp_path):
    _, out = run_copy
    early = tmp_path / "early"
    shutil.copytree(out, early)
    results = Results.load(out)
    first_tenth = set(results.trajectory.stamps_ns[: len(results.trajectory) // 10].tolist())
    lines = (early / "tracks.csv").read_text().splitlines()
    kept = [lines[0]] + [row for row in lines[1:] if int(row.split(",")[0]) in first_tenth]
    assert len(kept) > 1, "the small run should track something in its first tenth"
    (early / "tracks.csv").write_text("\n".join(kept) + "\n")
    picks = pick_moments(Results.load(early))
    assert picks and all(k < len(results.trajectory) // 10 for k in picks)


def test_timing_columns_are_the_stages(run_copy):
    _, out = run_copy
    timing = read_timing(out / "timing.csv")
    assert "registration" in timing.stages and "clean" in timing.stages and "total" not in timing.stages
    assert timing.ms.shape == (40, len(timing.stages)) and (timing.ms >= 0).all()
    # the mapper's own thread: not a stage, its mean CPU ms said beside them
    assert "mapper" not in timing.stages and "mapper_cpu" not in timing.stages
    with (out / "timing.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert timing.mapper_cpu_ms == pytest.approx(np.mean([float(r["mapper_cpu_ms"]) for r in rows]))
    assert timing.mapper_cpu_ms > 0
    assert "clustering_cpu" not in timing.stages and timing.clustering_cpu_ms > 0  # the detection process
    page = write_report(out).read_text()
    assert f"{timing.mapper_cpu_ms:.1f} CPU ms a sweep" in page
    assert f"{timing.clustering_cpu_ms:.1f} CPU ms a sweep on average (<code>clustering_cpu_ms" in page


def test_report_of_a_folder_that_is_no_run_is_one_line(tmp_path):
    with pytest.raises(ResultsError, match="not a rugslam map output"):
        write_report(tmp_path)
    assert not (tmp_path / REPORT_NAME).exists()


def test_height_raster_keeps_the_highest_point_per_cell():
    extent = Extent(0.0, 4.0, 0.0, 2.0)
    points = np.array([[0.5, 0.5, 1.0], [0.6, 0.4, 3.0], [3.5, 1.5, -2.0], [9.0, 9.0, 50.0]])  # last: outside
    img = height_raster(points, extent, px=4)  # 1 m cells: 2 rows, 4 columns
    assert img.shape == (2, 4)
    assert img[0, 0] == 3.0 and img[1, 3] == -2.0
    assert np.isnan(img).sum() == 6


def test_removed_points_are_the_raw_voxels_the_clean_map_lacks():
    raw = np.array([[0.05, 0.05, 0.05], [1.05, 0.05, 0.05], [2.05, 0.05, 0.05]])
    clean = np.array([[0.07, 0.06, 0.05], [2.05, 0.05, 0.05]])  # same voxels, other centroid
    assert np.array_equal(removed_points(raw, clean), raw[[1]])
