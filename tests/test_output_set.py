"""Output sets: a run's outputs move in whole or not at all; bad output paths fail up front."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rugslam.errors import OutputError, RugslamError
from rugslam.io import files
from rugslam.io.files import atomic_write_text, stale_temps
from rugslam.io.output_set import (
    JOURNAL,
    MANIFEST,
    OutputSet,
    check_output_dir,
    check_output_file,
    read_manifest,
    recover,
)


def _write_set(out: Path, tag: str, names: tuple[str, ...] = ("a.txt", "b.txt")) -> None:
    with OutputSet(out) as staged:
        for name in names:
            (staged / name).write_text(tag)
        (staged / "labels").mkdir()
        (staged / "labels" / "000000.label").write_text(tag)


def _contents(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): p.read_text() for p in sorted(out.rglob("*")) if p.is_file()}


def _temps(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_commit_moves_the_set_in_and_writes_a_manifest(tmp_path):
    out = tmp_path / "run"
    _write_set(out, "one")
    assert read_manifest(out) == ["a.txt", "b.txt", "labels"]
    assert _contents(out)["a.txt"] == "one" and _temps(tmp_path) == []


def test_exception_mid_set_keeps_the_previous_set(tmp_path):
    out = tmp_path / "run"
    _write_set(out, "one")
    before = _contents(out)
    for error in (RuntimeError, KeyboardInterrupt):
        with pytest.raises(error), OutputSet(out) as staged:
            (staged / "a.txt").write_text("two")
            raise error
        assert _contents(out) == before and _temps(tmp_path) == []


def test_a_new_set_replaces_the_old_one_and_drops_its_extra_entries(tmp_path):
    out = tmp_path / "run"
    _write_set(out, "one", ("a.txt", "b.txt", "futures.csv"))
    (out / "mine.txt").write_text("a user's file")  # not the run's: kept
    _write_set(out, "two")
    assert _contents(out) == {
        MANIFEST: (out / MANIFEST).read_text(),
        "a.txt": "two",
        "b.txt": "two",
        "labels/000000.label": "two",
        "mine.txt": "a user's file",
    }


def test_stale_staging_of_a_killed_run_is_removed(tmp_path):
    out = tmp_path / "run"
    _write_set(out, "one")
    script = (
        "import os, sys; from rugslam.io.output_set import OutputSet\n"
        "s = OutputSet(sys.argv[1]).__enter__(); (s / 'a.txt').write_text('half')\n"
        "os._exit(9)  # like SIGKILL: nothing is cleaned up\n"
    )
    subprocess.run([sys.executable, "-c", script, str(out)], check=False)
    assert len(_temps(tmp_path)) == 1 and stale_temps(tmp_path, "run")
    _write_set(out, "two")
    assert _temps(tmp_path) == [] and _contents(out)["a.txt"] == "two"


def test_a_commit_killed_midway_is_finished_by_the_next_run(tmp_path):
    out = tmp_path / "run"
    _write_set(out, "one", ("a.txt", "b.txt", "old.csv"))
    # a kill after the journal and the first renames: old manifest and a.txt moved already
    staged = OutputSet(out).__enter__()
    for name in ("a.txt", "b.txt"):
        (staged / name).write_text("two")
    staging = staged.path
    assert staging is not None
    (staging / MANIFEST).write_text(json.dumps({"entries": ["a.txt", "b.txt"]}))
    (staging / JOURNAL).write_text(
        json.dumps({"entries": ["a.txt", "b.txt", MANIFEST], "replaces": ["old.csv", "labels"]})
    )
    (staging / ".old").mkdir()
    os.rename(out / MANIFEST, staging / ".old" / MANIFEST)
    os.rename(out / "a.txt", staging / ".old" / "a.txt")
    os.rename(staging / "a.txt", out / "a.txt")
    files._ACTIVE.discard(staging)  # as if its process had died
    assert read_manifest(out) is None  # a reader sees: no committed set here
    recover(out)
    assert _contents(out) == {MANIFEST: (out / MANIFEST).read_text(), "a.txt": "two", "b.txt": "two"}
    assert _temps(tmp_path) == []


def test_stale_single_file_temporaries_inside_out_are_removed(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    legacy = out / ".bag.abcd1234.tmp"  # an older rugslam's, without owner file
    legacy.mkdir()
    os.utime(legacy, (1, 1))
    _write_set(out, "one")
    assert not legacy.exists()


def test_atomic_write_removes_stale_temporaries_of_its_target(tmp_path):
    stale = tmp_path / ".x.txt.abcd1234.tmp"
    stale.mkdir()
    (stale / files.OWNER_FILE).write_text("999999999 1\n")  # no such process
    atomic_write_text(tmp_path / "x.txt", "new")
    assert not stale.exists() and (tmp_path / "x.txt").read_text() == "new"


def test_live_owners_temporaries_are_kept(tmp_path):
    live = tmp_path / ".x.txt.abcd1234.tmp"
    live.mkdir()
    (live / files.OWNER_FILE).write_text(f"{os.getppid()} {files._start_token(os.getppid())}\n")
    assert stale_temps(tmp_path) == []


# ---------------------------------------------------------------------------------------
# check_output_dir / check_output_file


def test_check_output_dir_accepts_new_and_existing_folders(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert (tmp_path / "a").is_dir() and not (tmp_path / "a" / "b").exists()
    assert check_output_dir(tmp_path) == tmp_path
    assert not list((tmp_path / "a").iterdir())  # the probe is gone


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("file.txt", "is a file, not a folder"),
        ("file.txt/x", "which is a file"),
        ("file.txt/x/y", "which is a file"),
    ],
)
def test_check_output_dir_rejects_files_and_paths_under_files(tmp_path, target, message):
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(OutputError) as info:
        check_output_dir(tmp_path / target)
    text = str(info.value)
    assert isinstance(info.value, RugslamError) and "\n" not in text
    assert text.startswith(f"-o {tmp_path / target}: ") and message in text


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders (os.access says yes)")
def test_check_output_dir_rejects_a_read_only_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="not writable"):
            check_output_dir(ro / "out")
    finally:
        ro.chmod(0o700)


def test_check_output_file(tmp_path):
    (tmp_path / "f").write_text("x")
    assert check_output_file(tmp_path / "new" / "dump.npz", "--dump") == tmp_path / "new" / "dump.npz"
    with pytest.raises(OutputError, match="^--dump .*: is a folder"):
        check_output_file(tmp_path, "--dump")
    with pytest.raises(OutputError, match="which is a file"):
        check_output_file(tmp_path / "f" / "dump.npz", "--dump")


def test_ctrl_c_during_the_commit_waits_until_the_set_is_whole(tmp_path, monkeypatch):
    import signal

    from rugslam.io import output_set

    out = tmp_path / "run"
    _write_set(out, "one", ("a.txt", "b.txt", "c.txt"))
    roll_forward = output_set._roll_forward

    def interrupted(staging, target):
        os.kill(os.getpid(), signal.SIGINT)  # blocked: delivered once the set is in
        roll_forward(staging, target)

    monkeypatch.setattr(output_set, "_roll_forward", interrupted)
    # Ctrl-C as a terminal delivers it, even where this process was started with SIGINT ignored
    # (a background job of a non-interactive shell: Python then keeps SIG_IGN)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            _write_set(out, "two", ("a.txt", "b.txt", "c.txt"))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert set(_contents(out).values()) - {(out / MANIFEST).read_text()} == {"two"}
    assert _temps(tmp_path) == []


def test_atomic_path_replaces_a_folder_whole(tmp_path):
    target = tmp_path / "model"
    target.mkdir()
    (target / "old.pt").write_text("old")
    with files.atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "new.pt").write_text("new")
    assert [p.name for p in target.iterdir()] == ["new.pt"] and _temps(tmp_path) == []
