"""A run's outputs survive Ctrl-C and SIGKILL: streamed per sweep, every file present whole.

"Present" (rugslam.io.output_set.LiveSet): a name in the output folder that does not start
with a dot. After a SIGKILL each such file must parse completely, and a re-run into the same
folder must work and leave a complete set.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from odometry_sim import small_recording

from rugslam.config import load_config
from rugslam.io.bag_reader import open_bag
from rugslam.io.labels import read_labels
from rugslam.io.output_set import MANIFEST, LiveSet, read_manifest, recover
from rugslam.io.pointcloud2 import sweep_from_pointcloud2
from rugslam.io.poses import read_kitti, read_tum
from rugslam.io.stream_file import StreamFile
from rugslam.outputs import FUTURE_COLUMNS, RUN_FILES_ENTRIES, TIMING_COLUMNS, TRACK_COLUMNS
from rugslam.sim.record import LIDAR_TOPIC


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return small_recording(tmp_path_factory)


@pytest.fixture(scope="module")
def sweep_sizes(recording) -> list[int]:
    """Points per sweep of the recording, in bag order (what each label file must hold)."""
    with open_bag(recording / "bag") as bag:
        return [len(sweep_from_pointcloud2(msg)) for _, _, msg in bag.messages([LIDAR_TOPIC])]


def _start_map(bag: Path, out: Path, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "rugslam.cli", "map", str(bag), "-o", str(out), "-q", *extra]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _poses_streamed(out: Path) -> int:
    try:
        return max(0, (out / "poses_tum.txt").read_bytes().count(b"\n") - 1)
    except OSError:
        return 0


def _wait_for_sweeps(proc: subprocess.Popen, out: Path, n: int, timeout_s: float = 240.0) -> int:
    deadline = time.monotonic() + timeout_s
    while (done := _poses_streamed(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run did not get going"
        time.sleep(0.02)
    return done


def _csv_rows(path: Path, columns: tuple[str, ...]) -> list[list[str]]:
    """Data rows of a streamed CSV: header as expected, every row whole (all fields numbers
    where the column is numeric)."""
    text = path.read_text()
    assert text.endswith("\n"), f"{path.name} ends inside a line"
    lines = text.splitlines()
    assert lines[0] == ",".join(columns)
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        assert len(row) == len(columns), (path.name, row)
        for name, value in zip(columns, row, strict=True):
            if name not in ("class", "state"):
                float(value)
    return rows


def _check_present(out: Path, sweep_sizes: list[int]) -> int:
    """Every file present in OUT is whole and parses; returns the sweeps its poses hold."""
    present = [p for p in out.rglob("*") if p.is_file() and not any(s.startswith(".") for s in p.parts[-2:])]
    names = {p.relative_to(out).as_posix().split("/")[0] for p in present}
    assert names <= set(RUN_FILES_ENTRIES), names
    poses = len(read_tum(out / "poses_tum.txt"))
    assert poses >= 1
    if (out / "poses_kitti.txt").exists():  # streamed right after the TUM line
        assert len(read_kitti(out / "poses_kitti.txt")) in (poses - 1, poses)
    timing = _csv_rows(out / "timing.csv", TIMING_COLUMNS)
    assert len(timing) in (poses - 1, poses)
    assert [int(r[0]) for r in timing] == list(range(len(timing)))  # one row per sweep, in order
    _csv_rows(out / "tracks.csv", TRACK_COLUMNS)
    _csv_rows(out / "futures.csv", FUTURE_COLUMNS)
    load_config(out / "config.yaml")
    for path in (out / "labels").glob("*.label"):
        read_labels(path, expected=sweep_sizes[int(path.stem)])
    for name in ("summary.json",):
        if (out / name).exists():
            json.loads((out / name).read_text())
    return poses


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if p.name != MANIFEST]


def test_sigkill_leaves_whole_files_and_a_rerun_works(recording, sweep_sizes, tmp_path):
    out = tmp_path / "map"
    short = tmp_path / "delay5.yaml"  # a short delay, so that labels stream within the 12 sweeps
    short.write_text("mapping: {delay_sweeps: 5}\n")
    proc = _start_map(recording / "bag", out, "--config", str(short))
    seen = _wait_for_sweeps(proc, out, 12)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert read_manifest(out) is None  # not a complete set
    kept = _check_present(out, sweep_sizes)
    assert kept >= seen  # nothing streamed is lost: at most the sweep in progress
    # the labels of all but the mapper's held sweeps (mapping.delay_sweeps), the one in progress
    # and those in the mapper thread's queue (its depth 2, and the one it works on)
    assert len(list((out / "labels").glob("*.label"))) >= kept - 1 - 5 - 1 - 3
    # the run's own folder beside OUT stays, with a dead owner: the next run settles it
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".map.")]

    rerun = _start_map(recording / "bag", out, "--max-frames", "15")
    stdout, stderr = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, stderr
    assert read_manifest(out) == sorted(RUN_FILES_ENTRIES)
    assert len(read_tum(out / "poses_tum.txt")) == 15
    assert len(list((out / "labels").glob("*.label"))) == 15  # the killed run's later labels are gone
    assert json.loads((out / "summary.json").read_text())["sweeps"] == 15
    assert not _temporaries(out) and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_sigint_writes_a_complete_set_of_the_sweeps_done(recording, sweep_sizes, tmp_path):
    out = tmp_path / "map"
    proc = _start_map(recording / "bag", out)
    seen = _wait_for_sweeps(proc, out, 8)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["sweeps"] >= seen
    assert read_manifest(out) == sorted(RUN_FILES_ENTRIES)
    assert _check_present(out, sweep_sizes) == summary["sweeps"]  # the optimised poses, one per sweep
    assert len(list((out / "labels").glob("*.label"))) == summary["sweeps"]  # held sweeps flushed
    assert not _temporaries(out)


# ---------------------------------------------------------------------------------------
# the pieces: a stream file under SIGKILL, the live set's ends


_APPENDER = """
import sys
from pathlib import Path
from rugslam.io.stream_file import StreamFile
out, spare = Path(sys.argv[1]), Path(sys.argv[2])
f = StreamFile(out / "s.csv", spare, b"k,v\\n")
# blocks of 4 MB (a write() the kernel cuts between pages when the process is killed in it)
blocks = ["".join(f"{k},{i:07d}\\n" for i in range(400_000)).encode() for k in (0, 1)]
print("ready", flush=True)
k = 0
while True:
    f.append(blocks[k % 2])
    k += 1
"""

#: Bytes of one of the appender's blocks.
_BLOCK = 400_000 * 10


def test_stream_file_is_whole_whenever_killed(tmp_path):
    """A plain append killed this way ends inside a line nearly every time; a StreamFile never."""
    for attempt in range(4):
        out, spare = tmp_path / f"o{attempt}", tmp_path / f"s{attempt}"
        out.mkdir()
        spare.mkdir()
        argv = [sys.executable, "-c", _APPENDER, str(out), str(spare)]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.05 + 0.07 * attempt)
        proc.kill()
        proc.wait()
        data = (out / "s.csv").read_bytes()
        assert data.startswith(b"k,v\n") and (len(data) - 4) % _BLOCK == 0, len(data)
        keys = np.frombuffer(data[4:], np.uint8).reshape(-1, 10)[:, 0] - ord("0")  # each line's block
        assert np.array_equal(keys, np.arange(len(keys)) // 400_000 % 2)  # whole blocks, in order


def test_stream_file_appends_and_closes(tmp_path):
    f = StreamFile(tmp_path / "a.txt", tmp_path, b"h\n")
    assert (tmp_path / "a.txt").read_text() == "h\n"
    for k in range(5):
        f.append(f"{k}\n".encode())
        assert (tmp_path / "a.txt").read_text() == "h\n" + "".join(f"{i}\n" for i in range(k + 1))
    f.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert f.size == len("h\n0\n1\n2\n3\n4\n")


def _previous_set(out: Path) -> dict[str, bytes]:
    out.mkdir()
    (out / "a.txt").write_text("old a\n")
    (out / "user.txt").write_text("not the run's\n")
    (out / MANIFEST).write_text(json.dumps({"entries": ["a.txt", "gone.txt"]}))
    (out / "gone.txt").write_text("old entry the new set lacks\n")
    return {p.name: p.read_bytes() for p in out.iterdir()}


def test_live_set_commits_and_drops_the_previous(tmp_path):
    out = tmp_path / "out"
    _previous_set(out)
    with LiveSet(out, ["a.txt", "b"]) as live:
        assert read_manifest(out) is None and not (out / "a.txt").exists()
        (live / "a.txt").write_text("new\n")
        live.mark_streamed()
    assert read_manifest(out) == ["a.txt"]
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "a.txt", "user.txt"])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_live_set_ending_before_a_whole_sweep_puts_the_previous_back(tmp_path, error):
    out = tmp_path / "out"
    before = _previous_set(out)
    with pytest.raises(error), LiveSet(out, ["a.txt"]) as live:
        (live / "a.txt").write_text("half\n")
        raise error
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_live_set_crash_after_sweeps_keeps_them_but_ctrl_c_does_not(tmp_path):
    out = tmp_path / "out"
    before = _previous_set(out)
    with pytest.raises(KeyboardInterrupt), LiveSet(out, ["a.txt"]) as live:
        (live / "a.txt").write_text("new\n")
        live.mark_streamed()
        raise KeyboardInterrupt  # a second Ctrl-C: the user abandons the run
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with pytest.raises(RuntimeError), LiveSet(out, ["a.txt"]) as live:
        (live / "a.txt").write_text("new\n")
        live.mark_streamed()
        raise RuntimeError("a bug")
    assert (out / "a.txt").read_text() == "new\n" and read_manifest(out) is None


_KILLED = """
import os, signal, sys
from rugslam.io.output_set import LiveSet
live = LiveSet(sys.argv[1], ["a.txt"]).__enter__()
(live / "a.txt").write_text("new\\n")
if sys.argv[2] == "streamed":
    live.mark_streamed()
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("phase", ["streaming", "streamed"])
def test_killed_live_set_is_settled_by_the_next_run(tmp_path, phase):
    out = tmp_path / "out"
    before = _previous_set(out)
    proc = subprocess.run([sys.executable, "-c", _KILLED, str(out), phase])
    assert proc.returncode == -signal.SIGKILL
    assert (out / "a.txt").read_text() == "new\n"  # present, whole
    recover(out)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    if phase == "streamed":  # whole sweeps stay; the previous set is gone
        assert (out / "a.txt").read_text() == "new\n" and read_manifest(out) is None
        assert not (out / "gone.txt").exists() and (out / "user.txt").exists()
    else:  # nothing whole of the run: as if it had not started
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_second_run_on_a_live_folder_is_refused(tmp_path):
    from rugslam.errors import OutputError

    out = tmp_path / "out"
    with LiveSet(out, ["a.txt"]):
        # another process's live run: this process's own folder counts as live too
        with pytest.raises(OutputError, match="another rugslam run .* is writing there"):
            LiveSet(out, ["a.txt"]).__enter__()
    assert os.path.isdir(out)
