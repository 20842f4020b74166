"""Ctrl-C (SIGINT) or SIGTERM as a request to stop at the next safe point, so a run keeps what it has.

Long loops (recording a scenario, mapping a bag) check ``stop.requested`` between units of
work and finish their outputs cleanly when it is set. A second signal raises
KeyboardInterrupt at once, for a user who does not want to wait. SIGTERM is what `timeout`,
`kill` and job schedulers send, so it gets the same treatment as Ctrl-C.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

#: The signals that ask a run to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass
class StopRequest:
    """Set when the user (or a scheduler) asked the run to stop."""

    requested: bool = False
    signal_name: str | None = None  # the first signal received, e.g. "SIGTERM"


@contextmanager
def graceful_interrupt() -> Iterator[StopRequest]:
    """Within the block, the first SIGINT or SIGTERM sets ``requested``; the second raises.

    The second one raises KeyboardInterrupt whichever of the two it is. Outside the main
    thread (where Python cannot install handlers) it is a no-op flag.
    """
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):  # noqa: ARG001 - signal handler signature
        if stop.requested:
            raise KeyboardInterrupt
        stop.requested = True
        stop.signal_name = signal.Signals(signum).name

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
