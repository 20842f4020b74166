"""Atomic file output: a reader never sees a half-written file.

Each writer writes to a temporary sibling and renames it over the target (rename is atomic
on POSIX within one file system), so an interrupted run leaves either the old file, the new
one, or nothing, never a truncated one.

Every temporary folder carries an owner file (pid and process start time). A process that is
killed (SIGKILL, power loss) cannot remove its temporaries; the next writer of the same
target finds them by name, sees that their owner is gone, and removes them.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

#: Name of the file inside a temporary folder that names the process owning it.
OWNER_FILE = ".owner"
#: Temporaries made by this process and not yet finished (never stale to us).
_ACTIVE: set[Path] = set()
#: mkdtemp's random part: 8 characters of [a-z0-9_].
_TEMP_NAME = re.compile(r"^\.(?P<target>.+)\.[a-z0-9_]{8}\.tmp$")
_STARTED = time.time()


def _start_token(pid: int) -> str:
    """Start time of process ``pid`` (clock ticks since boot) where /proc has it, else ''.

    With the pid it tells a live owner from an unrelated process that reuses the pid.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat.rsplit(")", 1)[-1].split()[19]  # field 22 of proc(5), counted after "comm"


def _alive(pid: int, token: str) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return not token or _start_token(pid) in ("", token)


def make_temp_dir(target: Path) -> Path:
    """A new temporary folder ``.<target name>.<random>.tmp`` beside ``target``, owned by us."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    _ACTIVE.add(tmp)
    (tmp / OWNER_FILE).write_text(f"{os.getpid()} {_start_token(os.getpid())}\n")
    return tmp


def release_temp_dir(tmp: Path) -> None:
    """Remove a temporary folder made by :func:`make_temp_dir`."""
    shutil.rmtree(tmp, ignore_errors=True)
    _ACTIVE.discard(tmp)


def is_stale(tmp: Path) -> bool:
    """Whether temporary folder ``tmp`` belongs to no running writer.

    Its owner file names a process that is gone (or is this process, which does not hold it);
    a folder without one (an older rugslam, or a writer killed before writing it) is stale
    when it is older than this process.
    """
    if tmp in _ACTIVE:
        return False
    try:
        pid_text, _, token = (tmp / OWNER_FILE).read_text().strip().partition(" ")
        pid = int(pid_text)
    except (OSError, ValueError):
        try:
            return tmp.stat().st_mtime < _STARTED
        except OSError:
            return False  # already gone
    if pid == os.getpid():
        return True
    return not _alive(pid, token.strip())


def stale_temps(folder: Path, target: str | None = None) -> list[Path]:
    """Stale temporary folders in ``folder`` (of ``target`` only, when given)."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return []
    found = []
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if not match or (target is not None and match["target"] != target):
            continue
        if entry.is_dir() and not entry.is_symlink() and is_stale(entry):
            found.append(entry)
    return found


def remove_stale_temps(folder: Path, target: str | None = None) -> list[Path]:
    """Remove the stale temporaries in ``folder`` (see :func:`stale_temps`); returns them."""
    found = stale_temps(folder, target)
    for tmp in found:
        shutil.rmtree(tmp, ignore_errors=True)
    return found


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    Works for files and folders alike: whatever the body creates at the yielded path
    replaces ``path``. On an exception the temporary is removed and ``path`` is untouched.
    An existing folder at ``path`` is first renamed into the temporary, not deleted in
    place, so a kill while it is removed cannot leave half of it under the final name.
    Stale temporaries of ``path`` from killed runs are removed first.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path.parent, path.name)
    holder = make_temp_dir(path)
    tmp = holder / path.name
    try:
        yield tmp
        if path.is_dir() and not path.is_symlink():
            os.replace(path, holder / ".old")
        os.replace(tmp, path)
    finally:
        release_temp_dir(holder)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
