"""Running the real command line in the study tests: to the end, or started and watched."""

import json
import os
import time

from cli_helpers import ROOT, cli, spawn

#: A 2 s task through a cloud: a study trial of it takes about a second.
TINY = {"name": "tiny", "start_deg": [0, 40, 90], "speed_deg_s": 6.0,
        "waypoints_deg": [[0, 40, 90], [0, 52, 90]],
        "clouds": [{"center_deg": [0, 46, 90], "intensity": 0.8}]}


def _env():
    return {k: v for k, v in os.environ.items() if k != "DISPLAY"}


def run(*args, timeout=120):
    """``bullet-therapy ARGS`` to its end, as a user runs it (no display)."""
    return cli(*args, cwd=ROOT, timeout=timeout, env=_env())


def start(*args, group=False):
    """``bullet-therapy ARGS`` started, not waited for; ``group``: in a process group of its own
    (as a terminal's foreground job, which Ctrl+C signals as a whole)."""
    return spawn(*args, cwd=ROOT, env=_env(), start_new_session=group)


def wait_for(what, timeout=60.0, proc=None):
    """``what()`` once it is true (polled), failing if ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = what()
        if got:
            return got
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended first: {proc.stderr.read()[-2000:]}")
        time.sleep(0.02)
    raise AssertionError("timed out")


def lock_info(out):
    """What ``out/.lock`` says (read from another process than the holder: closing a
    descriptor of it in the holder would drop the holder's lock)."""
    try:
        return json.loads((out / ".lock").read_text())
    except (OSError, ValueError):
        return None
