"""A worker process forked beside the main one, that ends with it.

The run's processes (:mod:`rugslam.objects.detection.worker`, :mod:`rugslam.mapping.process`)
are forked, so they hold the very objects the main process built (a detector, a mapper), and
nothing is pickled to start them. Each talks to the main process over one duplex pipe. It
ignores Ctrl-C and SIGTERM: the main process decides when a run stops (after the sweep in
progress, which still needs the worker). It ends when the main process sends None, closes the
pipe or dies (the fork's copy of the main process's end is closed in the child, or the pipe
would never end).
"""

from __future__ import annotations

import multiprocessing
import queue
import signal
import threading
import weakref
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any


class ForkedWorker:
    """``target(conn, *args)`` in a forked process; ``conn`` is the main process's end.

    ``owner`` is the object whose life the process shares: when it is collected (or at
    :meth:`close`) the process is asked to end, then killed if it does not within ``join_s``.
    """

    def __init__(
        self,
        owner: object,
        target: Callable[..., None],
        args: tuple[Any, ...],
        name: str,
        join_s: float = 10.0,
    ) -> None:
        ctx = multiprocessing.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_enter, args=(target, child, self.conn, args), daemon=True, name=name
        )
        self.process.start()
        child.close()
        self._finalizer = weakref.finalize(owner, _stop, self.conn, self.process, join_s)

    def exit_text(self) -> str:
        """The process's exit code, for an error message."""
        code = self.process.exitcode
        return f"exit code {code}" if code is not None else "exit code unknown"

    def close(self) -> None:
        """Ask the process to end and wait for it (idempotent)."""
        self._finalizer()


def _enter(
    target: Callable[..., None], conn: Connection, parent_end: Connection, args: tuple[Any, ...]
) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent_end.close()
    target(conn, *args)


def _stop(conn: Connection, process: multiprocessing.process.BaseProcess, join_s: float) -> None:
    try:
        conn.send(None)
    except (BrokenPipeError, OSError):
        pass
    conn.close()
    process.join(timeout=join_s)
    if process.is_alive():
        process.kill()
        process.join()


def serve_queued(conn: Connection, work: Callable[[queue.SimpleQueue, queue.SimpleQueue], None]) -> None:
    """A worker process's loop: ``work(requests, replies)`` takes the main process's messages
    from ``requests`` (None at the end: None sent, or the pipe closed) and puts its replies into
    ``replies``, while two threads of their own read and write the pipe.

    So the main process's next message is taken in at once (it does not wait, mid-send, for the
    work on the previous one), and a reply and the next message can be on their way at once:
    two processes each blocked sending a large message would wait for ever.
    """
    requests: queue.SimpleQueue = queue.SimpleQueue()
    replies: queue.SimpleQueue = queue.SimpleQueue()
    reader = threading.Thread(
        target=_read_requests, args=(conn, requests), daemon=True, name="rugslam-pipe-in"
    )
    sender = threading.Thread(
        target=_send_replies, args=(conn, replies), daemon=True, name="rugslam-pipe-out"
    )
    reader.start()
    sender.start()
    try:
        work(requests, replies)
    finally:
        replies.put(None)
        sender.join()


def _read_requests(conn: Connection, requests: queue.SimpleQueue) -> None:
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the main process is gone
            message = None
        requests.put(message)
        if message is None:
            return


def _send_replies(conn: Connection, replies: queue.SimpleQueue) -> None:
    while (reply := replies.get()) is not None:
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):  # the main process is gone: nothing to say it to
            return
