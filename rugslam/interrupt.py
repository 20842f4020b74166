"""Ctrl-C as a request to stop at the next safe point, so a run keeps what it has.

Long loops (recording a scenario, mapping a bag) check ``stop.requested`` between units of
work and finish their outputs cleanly when it is set. A second Ctrl-C raises
KeyboardInterrupt at once, for a user who does not want to wait.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


@dataclass
class StopRequest:
    """Set when the user asked the run to stop."""

    requested: bool = False


@contextmanager
def graceful_interrupt() -> Iterator[StopRequest]:
    """Within the block, the first SIGINT sets ``requested``; the second raises.

    Outside the main thread (where Python cannot install handlers) it is a no-op flag.
    """
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):  # noqa: ARG001 - signal handler signature
        if stop.requested:
            raise KeyboardInterrupt
        stop.requested = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
