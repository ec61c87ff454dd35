"""Ctrl+C and SIGTERM end a trial the way the operator's End trial does: saved, then exit 130 / 143.

`interrupts_end` routes the two signals to a callable while a front end runs (the headless
trial routes them to `Trial.request_stop`, which a signal handler may call: the trial ends at
its next tick); `signal_exit_status` is the exit status a signal's name means (DESIGN.md
section 7), for every front end.

>>> signal_exit_status("SIGINT"), signal_exit_status("SIGTERM")
(130, 143)
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

from ..errors import EXIT_SIGINT, EXIT_SIGTERM

__all__ = ["SIGNAL_EXIT", "interrupts_end", "signal_exit_status"]

#: The signals that end a trial saved, and the exit status each means.
SIGNAL_EXIT = {"SIGINT": EXIT_SIGINT, "SIGTERM": EXIT_SIGTERM}


def signal_exit_status(name):
    """The exit status of a run a signal ended: 130 for SIGINT, 143 for SIGTERM."""
    return SIGNAL_EXIT[name]


@contextmanager
def interrupts_end(on_signal):
    """While inside, SIGINT and SIGTERM call ``on_signal(name)`` instead of killing the process
    (the caller ends its trial at the next sample and saves it); the old handlers come back
    afterwards."""
    old = {}

    def handler(signum, frame):
        on_signal(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:         # not the main thread: nothing to install
            pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
