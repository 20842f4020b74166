"""`rugslam map` end to end on a short simulated bag: every output written and parseable,
bad input as one line with exit status 2, an interrupted run still writes what it has."""

from __future__ import annotations

import json

import numpy as np
import pytest
from odometry_sim import small_recording

from rugslam.cli import main
from rugslam.config import Config, load_config
from rugslam.eval.trajectory import evaluate
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.frames import iter_frames
from rugslam.io.poses import read_kitti, read_tum
from rugslam.mapping.export import read_pcd
from rugslam.outputs import TIMING_COLUMNS
from rugslam.pipeline import run_map


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return small_recording(tmp_path_factory)


@pytest.fixture(scope="module")
def mapped(recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("mapped")
    return main(["map", str(recording / "bag"), "-o", str(out), "-q"]), out


def test_map_writes_every_output(mapped, recording, capsys):
    status, out = mapped
    assert status == 0
    gt = read_tum(recording / "ground_truth" / "lidar_poses_tum.txt")
    poses = read_tum(out / "poses_tum.txt")
    assert len(poses) == len(gt)
    assert np.array_equal(poses.stamps_ns, gt.stamps_ns)
    assert evaluate(poses, gt).ate.rmse < 0.025  # 0.011 measured
    kitti = read_kitti(out / "poses_kitti.txt")
    assert np.allclose(kitti.poses, poses.poses, atol=1e-6)
    points = read_pcd(out / "raw_map.pcd")
    assert len(points) > 10_000 and np.all(np.isfinite(points))
    clean = read_pcd(out / "static_map.pcd")
    assert 0.9 * len(points) < len(clean) <= len(points)  # the clean map is the raw one, less movers
    labels = sorted((out / "labels").glob("*.label"))
    assert len(labels) == len(gt)
    first = np.fromfile(labels[0], "<u4")
    with open_bag(recording / "bag") as bag:
        n_points = len(next(iter_frames(bag, "/lidar/points", "/imu/data")).sweep)
    assert len(first) == n_points and set(np.unique(first)) <= {0, 9, 251}
    assert load_config(out / "config.yaml") == Config()
    rows = (out / "timing.csv").read_text().splitlines()
    assert rows[0].split(",") == list(TIMING_COLUMNS)
    assert len(rows) == len(gt) + 1
    table = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    assert table[1:, TIMING_COLUMNS.index("registered")].all()  # every sweep after the first
    assert table[0, TIMING_COLUMNS.index("keyframe")] == 1
    tracks = (out / "tracks.csv").read_text().splitlines()
    assert tracks[0] == "stamp_ns,track_id,class,state,x,y,z,length,width,height,yaw,vx,vy,vz,score"
    futures = (out / "futures.csv").read_text().splitlines()
    assert futures[0] == "stamp_ns,track_id,horizon_s,x,y,z"
    if len(futures) > 1:  # every 0.1 s up to 4 s for each track at each sweep
        horizons = {row.split(",")[2] for row in futures[1:]}
        assert horizons == {f"{0.1 * k:.2f}" for k in range(1, 41)}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sweeps"] == len(gt) and summary["failed_registrations"] == 0 and not summary["warnings"]
    assert summary["stage_ms"]["registration"]["mean"] > 0 and len(summary["config_sha256"]) == 64
    page = (out / "report.html").read_text()  # written after the run, self-contained
    assert page.startswith("<!DOCTYPE html>") and "data:image/png;base64," in page
    # no address to fetch; not a bare "http": the images' base64 holds those four letters by chance
    # (about one run in 25, as their pixels follow the timing), but never a ":"
    assert "http://" not in page and "https://" not in page
    assert "ATE RMSE" in page  # a simulator bag: the scores against its ground truth are on the page


def test_map_respects_max_frames_and_topic_options(recording, tmp_path, capsys):
    args = ["map", str(recording / "bag"), "-o", str(tmp_path), "-q", "--max-frames", "5"]
    assert main([*args, "--lidar-topic", "/lidar/points", "--imu-topic", "/imu/data", "--no-report"]) == 0
    assert len(read_tum(tmp_path / "poses_tum.txt")) == 5
    assert not (tmp_path / "report.html").exists()
    text = capsys.readouterr().out
    assert "lidar   /lidar/points" in text and "mapped 5 sweeps" in text


def _rewrite(recording, path, lidar: bool, imu: bool, sweeps: int = 15) -> None:
    """A copy of the recording's first sweeps with only some topics."""
    with open_bag(recording / "bag") as bag, BagWriter(path) as out:
        out.write_tf_static(bag.static_transforms(), 0)
        for k, frame in enumerate(iter_frames(bag, "/lidar/points", "/imu/data")):
            if k >= sweeps:
                break
            if lidar:
                out.write_sweep("/lidar/points", frame.sweep)
            if imu:
                keep = frame.imu.stamps_ns >= frame.sweep.stamp_ns if k else slice(None)
                window = type(frame.imu)(
                    frame.imu.stamps_ns[keep],
                    frame.imu.angular_velocity[keep],
                    frame.imu.linear_acceleration[keep],
                )
                out.write_imu("/imu/data", window)


def test_no_lidar_topic_is_one_line(recording, tmp_path, capsys):
    _rewrite(recording, tmp_path / "bag", lidar=False, imu=True, sweeps=3)
    assert main(["map", str(tmp_path / "bag"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no lidar topic" in err


def test_no_imu_runs_lidar_only_or_refuses(recording, tmp_path, capsys, caplog):
    _rewrite(recording, tmp_path / "bag", lidar=True, imu=False)
    assert main(["map", str(tmp_path / "bag"), "-o", str(tmp_path / "out"), "-q"]) == 0
    assert "lidar-only" in caplog.text
    assert len(read_tum(tmp_path / "out" / "poses_tum.txt")) == 15
    strict = tmp_path / "strict.yaml"
    strict.write_text("slam:\n  require_imu: true\n")
    capsys.readouterr()
    assert main(["map", str(tmp_path / "bag"), "-o", str(tmp_path / "o2"), "--config", str(strict)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no IMU topic" in err


def test_missing_bag_and_bad_topic_are_one_line(recording, tmp_path, capsys):
    assert main(["map", str(tmp_path / "nothing"), "-o", str(tmp_path / "out")]) == 2
    assert main(["map", str(recording / "bag"), "-o", str(tmp_path / "out"), "--imu-topic", "/nope"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and "no such file" in lines[0] and "/nope" in lines[1]


def test_interrupted_run_writes_what_it_has(recording, tmp_path):
    def interrupt_after_12(frames):
        for k, frame in enumerate(frames):
            if k == 12:
                raise KeyboardInterrupt
            yield frame

    run = run_map(recording / "bag", tmp_path, frames=interrupt_after_12)
    assert run.interrupted and len(run.sweeps) == 12
    assert len(read_tum(tmp_path / "poses_tum.txt")) == 12
    assert len(read_pcd(tmp_path / "raw_map.pcd")) > 1000
    assert len(list((tmp_path / "labels").glob("*.label"))) == 12  # the held sweeps are flushed
    assert "interrupted after 12 sweeps" in run.format()


def test_ctrl_c_stops_after_the_sweep_in_progress(recording, tmp_path):
    """A real SIGINT while sweep 7 is read: the run stops at the next check, before sweep 7,
    and writes the 7 whole sweeps it has (no exception escapes)."""
    import os
    import signal

    def sigint_at_7(frames):
        for k, frame in enumerate(frames):
            if k == 7:
                os.kill(os.getpid(), signal.SIGINT)
            yield frame

    run = run_map(recording / "bag", tmp_path, frames=sigint_at_7)
    assert run.interrupted and len(run.sweeps) == 7
    assert len(read_tum(tmp_path / "poses_tum.txt")) == 7


def test_readme_library_example_runs(recording, capsys):
    """The README's Python example, run as written on a simulated bag."""
    from conftest import REPO

    text = (REPO / "README.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert '"out/demo/bag"' in code
    code = code.replace('"out/demo/bag"', repr(str(recording / "bag")))
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    gt = read_tum(recording / "ground_truth" / "lidar_poses_tum.txt")
    assert evaluate(namespace["trajectory"], gt).ate.rmse < 0.025
    assert "[[" in capsys.readouterr().out  # the 4x4 pose was printed


def test_the_same_bag_twice_gives_the_same_outputs(recording, tmp_path, capsys):
    for name in ("a", "b"):
        args = ["map", str(recording / "bag"), "-o", str(tmp_path / name), "-q", "--max-frames", "20"]
        assert main(args) == 0
    for file in ("poses_tum.txt", "tracks.csv", "static_map.pcd", "labels/000010.label"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes(), file


@pytest.mark.parametrize("where", ["process: true", "thread: false"])
def test_mapper_thread_gives_the_process_and_inline_outputs(mapped, recording, tmp_path, where):
    """mapping.thread (the default) against the mapper in a process of its own and inline: the
    same sweeps through the same mapper, so the same bytes."""
    _, default = mapped
    cfg = tmp_path / "other.yaml"
    cfg.write_text(f"mapping: {{{where}}}\n")
    out = tmp_path / "other"
    argv = ["map", str(recording / "bag"), "-o", str(out), "-q", "--config", str(cfg), "--no-report"]
    assert main(argv) == 0
    labels = sorted(p.name for p in (default / "labels").glob("*.label"))
    assert labels == sorted(p.name for p in (out / "labels").glob("*.label")) and labels
    for name in labels:
        assert (default / "labels" / name).read_bytes() == (out / "labels" / name).read_bytes()
    for name in ("static_map.pcd", "raw_map.pcd", "poses_tum.txt", "tracks.csv"):
        assert (default / name).read_bytes() == (out / name).read_bytes(), name


def test_timing_reports_the_mappers_own_time(mapped):
    """With the mapper in its thread (the default), its own time per sweep reaches timing.csv
    (mapper_ms, mapper_cpu_ms, after total_ms) and summary.json; total_ms stays the stages' sum."""
    _, out = mapped
    lines = (out / "timing.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[-4:] == ["total_ms", "mapper_ms", "mapper_cpu_ms", "clustering_cpu_ms"]
    table = np.array([[float(v) for v in r.split(",")] for r in lines[1:]])
    beside = ("total_ms", "mapper_ms", "mapper_cpu_ms", "clustering_cpu_ms")
    stages = [i for i, name in enumerate(header) if name.endswith("_ms") and name not in beside]
    total = table[:, header.index("total_ms")]
    np.testing.assert_allclose(total, table[:, stages].sum(axis=1), atol=0.006 * len(stages))
    cpu = table[:, header.index("mapper_cpu_ms")]
    assert (cpu >= 0).all() and cpu.sum() > 0 and (table[:, header.index("mapper_ms")] >= 0).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stage_ms"]["mapper_cpu"]["mean"] == pytest.approx(cpu.mean(), abs=0.01)
    assert summary["stage_ms"]["mapper_cpu"]["max"] == pytest.approx(cpu.max(), abs=0.01)
    assert summary["mapper_end_ms"]["cpu"] > 0  # the held sweeps, committed at the end


@pytest.mark.parametrize("where", ["inline", "thread", "process"])
def test_mapper_times_account_for_every_mapper_call(recording, where):
    """Every mapper call's time is reported once: in the sweep rows (inline: each sweep its own
    call) or, for what ends after the last row, in the end time."""
    from rugslam.pipeline import Pipeline

    cfg = Config.model_validate({"mapping": {"process": where == "process", "thread": where == "thread"}})
    thread = where != "inline"
    sweeps = 12
    with open_bag(recording / "bag") as bag:
        pipeline = Pipeline.from_bag(bag, cfg, objects=False)
        for _, frame in zip(range(sweeps), pipeline.frames(bag), strict=False):
            pipeline.step(frame)
        pipeline.finish()
        end_wall, end_cpu = pipeline.mapper_times()
    mapper = pipeline.mapper
    assert len(mapper.cpu_ms) == len(mapper.ms) == sweeps + 1  # one call per sweep, and finish
    wall = [s.timing_ms["mapper"] for s in pipeline.sweeps]
    cpu = [s.timing_ms["mapper_cpu"] for s in pipeline.sweeps]
    assert sum(cpu) + end_cpu == pytest.approx(sum(mapper.cpu_ms), rel=1e-9)
    assert sum(wall) + end_wall == pytest.approx(sum(mapper.ms), rel=1e-9)
    assert pipeline.mapper_times() == (0.0, 0.0)  # nothing is reported twice
    if not thread:
        assert cpu == mapper.cpu_ms[:sweeps] and wall == mapper.ms[:sweeps]
        assert end_cpu == mapper.cpu_ms[-1]
