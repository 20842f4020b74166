"""Reliability: the CLI against bad input and interruption, as a new user would meet them.

Every case ends in one of two ways: a complete, valid output set (exit 0, or 130 when asked to
stop) or one clear line on stderr with exit 2. Never a traceback, an "internal error", a
mixed or partial output set, a leaked temporary, or unbounded work.

The bag is a short simulated one (2 s, 32 beams, no camera), mutated by :func:`mutate_bag`.
Signals are real: `rugslam sim` runs as a subprocess and gets SIGINT, SIGTERM or SIGKILL
once it has recorded a few sweeps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from prediction_tracks import synthetic_tracks, write_track_file
from sim_helpers import tiny_scenario

from rugslam.cli import main
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.output_set import MANIFEST, read_manifest
from rugslam.io.pointcloud2 import sweep_from_pointcloud2
from rugslam.io.poses import read_tum
from rugslam.sim.groundtruth import read_labels
from rugslam.sim.record import LIDAR_TOPIC, record
from rugslam.sim.scenario import scenario_yaml
from rugslam.types import Sweep


def tiny(duration_s: float = 2.0, beams: int = 16, columns: int = 450):
    """The tiny world without camera; 16 x 450 points records fastest (the signal tests)."""
    return tiny_scenario(seed=5, duration_s=duration_s, camera=False, beams=beams, columns=columns)


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    """OUT of a 2 s recording: bag/ and ground_truth/ (32 x 900 points: enough to register)."""
    out = tmp_path_factory.mktemp("reliability") / "sim"
    record(tiny(beams=32, columns=900), out, progress=False)
    return out


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "tiny.yaml"
    path.write_text(scenario_yaml(tiny(30.0)))
    return path


def mutate_bag(src: Path, dst: Path, sweep_fn: Callable[[int, Sweep], Sweep]) -> Path:
    """Copy bag ``src`` to ``dst`` with every lidar sweep k replaced by ``sweep_fn(k, sweep)``."""
    with open_bag(src) as reader, BagWriter(dst) as writer:
        k = 0
        for topic, log_ns, msg in reader.messages():
            if topic == LIDAR_TOPIC:
                writer.write_sweep(topic, sweep_fn(k, sweep_from_pointcloud2(msg)))
                k += 1
            else:
                writer.write(topic, msg, log_ns)
    return dst


def run_cli(capsys, *argv: str) -> tuple[int, str, list[str]]:
    """(exit status, stdout, stderr lines) of `rugslam ARGV` run in this process."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, [line for line in captured.err.splitlines() if line.strip()]


def assert_one_line_error(capsys, *argv: str, expect: str) -> str:
    code, _, err = run_cli(capsys, *argv)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("rugslam: error: "), err
    assert "internal error" not in err[0] and expect in err[0], err[0]
    return err[0]


def temporaries(folder: Path) -> list[Path]:
    """Temporaries (ours: `.NAME.RANDOM.tmp`) in ``folder`` and one level below."""
    found = [p for p in folder.glob(".*.tmp")]
    return found + [p for sub in folder.iterdir() if sub.is_dir() for p in sub.glob(".*.tmp")]


# ---------------------------------------------------------------------------------------
# values checked up front: one line, exit 2


@pytest.mark.parametrize("duration", ["-3", "0", "nan", "inf", "1e12", "0.01"])
def test_sim_duration_out_of_range(capsys, tmp_path, duration):
    assert_one_line_error(capsys, "sim", "demo", "-o", tmp_path / "o", "--duration", duration, expect="")
    assert not (tmp_path / "o").exists()  # nothing done


def test_map_max_frames_below_one(capsys, sim_run, tmp_path):
    assert_one_line_error(
        capsys, "map", sim_run / "bag", "-o", tmp_path / "m", "--max-frames", "0", expect="--max-frames 0"
    )


def test_wrong_topic_role_reads_well(capsys, sim_run, tmp_path):
    argv = ["map", sim_run / "bag", "-o", tmp_path / "m", "--imu-topic", LIDAR_TOPIC]
    assert_one_line_error(capsys, *argv, expect="not an IMU message")


def test_sim_negative_seed(capsys, tmp_path):
    assert_one_line_error(capsys, "sim", "demo", "-o", tmp_path / "o", "--seed", "-5", expect="--seed -5")


@pytest.mark.parametrize("command", ["sim", "predict-train", "track-kitti"])
@pytest.mark.parametrize(("target", "expect"), [("f", "is a file"), ("f/x", "which is a file")])
def test_output_that_cannot_take_outputs(capsys, tmp_path, scenario_file, command, target, expect):
    (tmp_path / "f").write_text("x")
    out = tmp_path / target
    if command == "sim":
        argv = ["sim", scenario_file, "-o", out, "--duration", "0.2", "-q"]
    elif command == "track-kitti":
        argv = ["track", "kitti", _kitti_folder(tmp_path / "data", 3), "-o", out]
    else:  # checked before the tracks are even read
        argv = ["predict", "train", tmp_path / "none", "-o", out, "--past", "4", "--future", "4", "--hz", "5"]
    assert_one_line_error(capsys, *argv, expect=expect)


def test_eval_traj_bad_values_and_binary_files(capsys, sim_run, tmp_path):
    gt = sim_run / "ground_truth" / "lidar_poses_tum.txt"
    assert_one_line_error(capsys, "eval", "traj", gt, gt, "--max-diff", "-1", expect="--max-diff")
    assert_one_line_error(capsys, "eval", "traj", gt, gt, "--max-diff", "1e300", expect="--max-diff")
    assert_one_line_error(capsys, "eval", "traj", gt, gt, "--delta", "nan", expect="delta")
    binary = tmp_path / "poses.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    assert_one_line_error(capsys, "eval", "traj", binary, gt, expect="not a text")


CONFIG_CASES = {
    "min_range_above_max": ("slam:\n  min_range_m: 200\n", "min_range_m (200) must be below max_range_m"),
    "bool_for_float": ("slam:\n  max_range_m: true\n", "not a boolean"),
    "duplicate_key": ("slam:\n  max_range_m: 50\n  max_range_m: 60\n", "duplicate key 'max_range_m'"),
    "huge_float": ("slam:\n  max_range_m: 1e400\n", "finite number"),
    "yaml_inf": ("slam:\n  max_range_m: .inf\n", "finite number"),
    "nan_in_tracking": ("tracking:\n  meas_var_m2: .nan\n", "finite number"),
}


@pytest.mark.parametrize("case", list(CONFIG_CASES))
def test_config_relations_and_finite_numbers(capsys, tmp_path, case):
    text, expect = CONFIG_CASES[case]
    (tmp_path / "c.yaml").write_text(text)
    assert_one_line_error(capsys, "config", "dump", "--config", tmp_path / "c.yaml", expect=expect)


def test_ints_stay_accepted_for_floats(capsys, tmp_path):
    (tmp_path / "c.yaml").write_text("slam:\n  max_range_m: 80\n  min_range_m: 1e-1\n")
    code, out, _ = run_cli(capsys, "config", "dump", "--config", tmp_path / "c.yaml")
    assert code == 0 and "max_range_m: 80.0" in out


def test_binary_config_and_scenario(capsys, tmp_path):
    binary = tmp_path / "c.yaml"
    binary.write_bytes(bytes(range(128, 256)) * 8)
    assert_one_line_error(capsys, "config", "dump", "--config", binary, expect="not a text")
    assert_one_line_error(capsys, "sim", binary, "-o", tmp_path / "o", expect="not a text")


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("terrain:\n  size_m: 3000\n  mesh_resolution_m: 0.1\n", "terrain mesh cells"),
        ("duration_s: 3000\nsensors:\n  imu:\n    rate_hz: 2000\n", "IMU samples"),
        ("sensors:\n  lidar:\n    beams: 100000\n", "lidar points per sweep"),
    ],
)
def test_scenario_work_is_bounded(capsys, tmp_path, text, expect):
    (tmp_path / "big.yaml").write_text("name: big\n" + text)
    assert_one_line_error(capsys, "sim", tmp_path / "big.yaml", "-o", tmp_path / "o", expect=expect)


def test_scenario_file_errors_are_one_line(capsys, tmp_path, scenario_file):
    bad = tmp_path / "bad.yaml"
    bad.write_text(scenario_file.read_text().replace("duration_s: 30.0", "duration_s: -1"))
    assert_one_line_error(capsys, "sim", bad, "-o", tmp_path / "o", expect="duration_s")


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> tuple[Path, Path, list[str]]:
    """A tiny trained model (past 6), its tracks and the window arguments."""
    root = tmp_path_factory.mktemp("model")
    data = root / "tracks"
    data.mkdir()
    write_track_file(data / "a.txt", synthetic_tracks(10, 24, dim=3, seed=4), frame_step=2)
    (root / "tiny.yaml").write_text(
        "prediction:\n  conv_channels: 8\n  feature_size: 16\n  stage1_epochs: 2\n  stage2_epochs: 1\n"
    )
    window = ["--future", "8", "--hz", "5", "--config", str(root / "tiny.yaml")]
    argv = ["predict", "train", str(data), "-o", str(root / "model"), "--past", "6", *window, "-q"]
    assert main(argv) == 0
    return root / "model", data, window


def test_predict_eval_bad_values(capsys, tmp_path, model):
    folder, data, window = model
    base = ["predict", "eval", folder, data, *window]
    assert_one_line_error(capsys, *base, "--past", "6", "--best-of", "0", expect="--best-of 0")
    assert_one_line_error(capsys, *base, "--past", "6", "--best-of", "5", "100000", expect="memories")
    (tmp_path / "f").write_text("x")
    for dump in (tmp_path / "f" / "d.npz", tmp_path):
        code, out, err = run_cli(capsys, *base, "--past", "6", "--dump", dump)
        assert code == 2 and len(err) == 1 and "--dump" in err[0] and out == ""  # before the table
    assert_one_line_error(capsys, *base, "--past", "20", expect="trained with --past 6, not --past 20")


# ---------------------------------------------------------------------------------------
# KITTI tracking: bounded frame numbers, unknown classes

CALIB = """P2: 700 0 600 0 0 700 180 0 0 0 1 0
R_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0
"""


def _kitti_folder(root: Path, frame: int) -> Path:
    (root / "calib").mkdir(parents=True)
    (root / "calib" / "0000.txt").write_text(CALIB)
    for kind, row in (
        ("pointrcnn_3d", f"{frame},2,500,150,700,210,5.0,1.5,1.8,4.0,0.0,1.5,20.0,0.0,0.0"),
        ("rrc_2d", f"{frame},500,150,700,210,0.9"),
    ):
        folder = root / "detections" / kind / "Car"
        folder.mkdir(parents=True)
        (folder / "0000.txt").write_text(row + "\n")
    return root


def test_track_kitti_far_frame_is_an_error_not_gigabytes(capsys, tmp_path):
    data = _kitti_folder(tmp_path / "data", 99_999_999)
    started = time.perf_counter()
    argv = ["track", "kitti", data, "-o", tmp_path / "out", "--classes", "Car"]
    assert_one_line_error(capsys, *argv, expect="frame number 1e+08")
    assert time.perf_counter() - started < 5


def test_eval_kitti_tracking_unknown_class(capsys, tmp_path):
    row = "0 1 Car 0 0 0 500 150 700 210 1.5 1.8 4.0 0.0 1.5 20.0 0.0"
    for folder in ("gt", "res"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "0000.txt").write_text(row + ("" if folder == "gt" else " 1.0") + "\n")
    argv = ["eval", "kitti-tracking", tmp_path / "gt", tmp_path / "res", "--classes", "bicycle"]
    expect = "no ground truth of class 'bicycle' in the evaluated sequences (classes there: car)"
    assert_one_line_error(capsys, *argv, expect=expect)


# ---------------------------------------------------------------------------------------
# corrupted bags through `rugslam map`


def _nan_times(every: int) -> Callable[[int, Sweep], Sweep]:
    def mutate(k: int, sweep: Sweep) -> Sweep:
        if k % every or sweep.time is None:
            return sweep
        time = sweep.time.copy()
        time[:: 3 if k % 2 else 1] = np.nan  # some sweeps all NaN, some a third
        time[-1] = np.inf if k % 2 else time[-1]
        return Sweep(sweep.stamp_ns, sweep.xyz, time, sweep.intensity, sweep.ring, sweep.frame_id)

    return mutate


def _nan_points(k: int, sweep: Sweep) -> Sweep:
    xyz = sweep.xyz.copy()
    xyz[::5] = np.nan
    return Sweep(sweep.stamp_ns, xyz, sweep.time, sweep.intensity, sweep.ring, sweep.frame_id)


def _times_in_ms(k: int, sweep: Sweep) -> Sweep:  # wrong units: 0..100 instead of 0..0.1 s
    time = None if sweep.time is None else (sweep.time * 1000).astype(np.float32)
    return Sweep(sweep.stamp_ns, sweep.xyz, time, sweep.intensity, sweep.ring, sweep.frame_id)


def _absurd_times(k: int, sweep: Sweep) -> Sweep:
    time = sweep.time.copy()
    if k == 0:
        time[:] = np.nan  # untimed
    elif k == 1:
        time[5] = np.inf  # one bad point
    elif k == 2:
        time[7] = 3e38  # finite, but beyond any int64 stamp once added
    return Sweep(sweep.stamp_ns, sweep.xyz, time, sweep.intensity, sweep.ring, sweep.frame_id)


def test_frames_survive_absurd_point_times(sim_run, tmp_path, caplog):
    from rugslam.io.frames import iter_frames

    bag = mutate_bag(sim_run / "bag", tmp_path / "bag", _absurd_times)
    with open_bag(bag) as reader:
        frames = list(iter_frames(reader, LIDAR_TOPIC, "/imu/data"))
    assert len(frames) == 20 and frames[0].sweep.time is None
    for frame in frames[1:3]:
        assert np.all(np.isfinite(frame.sweep.time)) and frame.sweep.time.max() < 0.2
        assert 0 < frame.imu.stamps_ns[-1] - frame.sweep.stamp_ns < 0.2e9  # the window stays one sweep
    assert sum("per-point times" in r.message for r in caplog.records) == 1  # warned once


@pytest.mark.parametrize(
    "mutation", [pytest.param(_nan_times(3), id="nan-times"), pytest.param(_nan_points, id="nan-points")]
)
def test_map_keeps_going_through_corrupted_sweeps(capsys, sim_run, tmp_path, mutation):
    bag = mutate_bag(sim_run / "bag", tmp_path / "bag", mutation)
    code, out, err = run_cli(capsys, "map", bag, "-o", tmp_path / "map", "-q")
    assert code == 0, err
    assert not [line for line in err if "error" in line], err
    assert len(read_tum(tmp_path / "map" / "poses_tum.txt")) == 20  # every sweep kept


def test_map_times_in_wrong_units_do_not_crash(capsys, sim_run, tmp_path):
    bag = mutate_bag(sim_run / "bag", tmp_path / "bag", _times_in_ms)
    code, _, err = run_cli(capsys, "map", bag, "-o", tmp_path / "map", "-q")
    assert code in (0, 2) and not [line for line in err if "internal error" in line], err
    assert code == 2 or (tmp_path / "map" / "poses_tum.txt").is_file()


def test_nan_time_warning_gets_its_own_line(capsys, sim_run, tmp_path):
    bag = mutate_bag(sim_run / "bag", tmp_path / "bag", _nan_times(2))
    code = main(["map", str(bag), "-o", str(tmp_path / "map")])  # with the progress bar
    err = capsys.readouterr().err
    assert code == 0
    warnings = [chunk for line in err.split("\n") for chunk in [line.split("\r")[-1]] if "warning" in chunk]
    assert warnings and all(w.startswith("rugslam: warning: ") for w in warnings), warnings


def test_truncated_bag_is_one_line(capsys, sim_run, tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    for part in (sim_run / "bag").iterdir():
        data = part.read_bytes()
        (bag / part.name).write_bytes(data[: len(data) // 2] if part.suffix == ".mcap" else data)
    code, _, err = run_cli(capsys, "map", bag, "-o", tmp_path / "map", "-q")
    assert code in (0, 2) and not [line for line in err if "internal error" in line], err
    if code == 2:
        assert len(err) == 1


def test_map_bag_without_usable_points(capsys, sim_run, tmp_path):
    def no_points(k: int, sweep: Sweep) -> Sweep:
        return Sweep(sweep.stamp_ns, sweep.xyz[:0], None if sweep.time is None else sweep.time[:0])

    empty = mutate_bag(sim_run / "bag", tmp_path / "bag", no_points)
    out = tmp_path / "map"
    code, stdout, err = run_cli(capsys, "map", empty, "-o", out, "-q")
    assert "Write PCD failed" not in stdout
    if code == 2:  # one line, and nothing half-written
        assert len(err) == 1 and (not out.exists() or not any(out.iterdir()))
    else:  # or a whole set
        assert code == 0 and read_manifest(out)


@pytest.mark.parametrize(("target", "expect"), [("f", "is a file"), ("f/x", "which is a file")])
def test_map_checks_its_output_before_the_run(capsys, sim_run, tmp_path, target, expect):
    (tmp_path / "f").write_text("x")
    assert_one_line_error(capsys, "map", sim_run / "bag", "-o", tmp_path / target, "-q", expect=expect)


def test_map_outputs_are_one_set(capsys, sim_run, tmp_path, monkeypatch):
    """A second Ctrl-C while the outputs are written leaves the previous complete set."""
    out = tmp_path / "map"
    assert run_cli(capsys, "map", sim_run / "bag", "-o", out, "-q")[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    calls = {"n": 0}
    replace = os.replace

    def interrupted_replace(src, dst):  # the second file written meets a second Ctrl-C
        calls["n"] += 1
        if calls["n"] == 8 + 2:  # after the 8 sweeps' label files, written as the run goes
            raise KeyboardInterrupt
        return replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupted_replace)
    assert run_cli(capsys, "map", sim_run / "bag", "-o", out, "-q", "--max-frames", "8")[0] == 130
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert not temporaries(tmp_path)


# ---------------------------------------------------------------------------------------
# real signals to `rugslam sim`


def _start_sim(scenario: Path, out: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "rugslam.cli", "sim", str(scenario), "-o", str(out), "-q"]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_sweeps(proc: subprocess.Popen, out: Path, n: int, timeout_s: float = 30.0) -> None:
    """Until the run's staging folder holds ``n`` label files (n sweeps recorded)."""
    deadline = time.monotonic() + timeout_s
    pattern = f".{out.name}.*.tmp/ground_truth/labels/*.label"
    while len(list(out.parent.glob(pattern))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the simulation did not start"
        time.sleep(0.02)


def _check_sim_set(out: Path) -> int:
    """Every file of OUT parses and bag and ground truth agree; returns the sweep count."""
    assert read_manifest(out) == ["bag", "ground_truth"]
    gt = out / "ground_truth"
    labels = sorted((gt / "labels").glob("*.label"))
    poses = read_tum(gt / "lidar_poses_tum.txt")
    with open_bag(out / "bag") as bag:
        sweeps = [sweep_from_pointcloud2(msg) for _, _, msg in bag.messages([LIDAR_TOPIC])]
    assert len(labels) == len(poses) == len(sweeps) > 0
    assert all(len(read_labels(p)) == len(s) for p, s in zip(labels, sweeps, strict=True))
    rows = (gt / "objects.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * len(sweeps)  # header + 4 actors per sweep
    assert json.loads((out / MANIFEST).read_text())["entries"] == ["bag", "ground_truth"]
    return len(sweeps)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sim_stopped_by_a_signal_keeps_a_whole_prefix(tmp_path, scenario_file, sig):
    out = tmp_path / "out"
    proc = _start_sim(scenario_file, out)
    _wait_for_sweeps(proc, out, 3)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    sweeps = _check_sim_set(out)
    assert 3 <= sweeps < 300 and not temporaries(tmp_path)
    assert f"{sweeps / 10:.1f} s simulated" in stdout and "interrupted" in stdout  # what was recorded


def test_sim_killed_then_rerun(tmp_path, scenario_file):
    """SIGKILL leaves the previous set and a temporary; the rerun removes it and works."""
    out = tmp_path / "out"
    assert main(["sim", str(scenario_file), "-o", str(out), "--duration", "0.3", "-q"]) == 0
    before = {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    (out / "map").mkdir()
    (out / "map" / "poses_tum.txt").write_text("a user's file\n")  # not the simulator's
    proc = _start_sim(scenario_file, out)
    _wait_for_sweeps(proc, out, 5)
    proc.kill()
    proc.wait(timeout=10)
    after = {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == {**before, "map/poses_tum.txt": b"a user's file\n"}  # previous set, whole
    assert temporaries(tmp_path)  # what SIGKILL cannot clean up
    assert main(["sim", str(scenario_file), "-o", str(out), "--duration", "0.5", "-q"]) == 0
    assert _check_sim_set(out) == 5 and not temporaries(tmp_path)
    assert (out / "map" / "poses_tum.txt").read_text() == "a user's file\n"


def test_sim_second_interrupt_keeps_the_previous_set(tmp_path, scenario_file):
    out = tmp_path / "out"
    assert main(["sim", str(scenario_file), "-o", str(out), "--duration", "0.4", "-q"]) == 0
    proc = _start_sim(scenario_file, out)
    _wait_for_sweeps(proc, out, 3)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    # the previous set (aborted), or the new prefix where the kernel merged the two signals
    # into one (a stop request): whole either way
    assert _check_sim_set(out) >= 3 and not temporaries(tmp_path)
    assert "Traceback" not in stderr


def test_sim_stopped_while_the_world_is_built_keeps_the_previous_set(tmp_path, monkeypatch):
    from rugslam.sim import record as record_module

    out = tmp_path / "out"
    record(tiny(0.3), out, progress=False)
    before = {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    build = record_module.build

    def interrupted_build(scenario):
        os.kill(os.getpid(), signal.SIGINT)  # the first Ctrl-C: a stop request
        return build(scenario)

    monkeypatch.setattr(record_module, "build", interrupted_build)
    with pytest.raises(KeyboardInterrupt):
        record(tiny(0.5), out, progress=False)
    assert {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not temporaries(tmp_path)
