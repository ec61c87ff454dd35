"""``bullet-therapy calibrate serial:PORT|serial:auto``: a board's guided calibration on the
terminal (`bullet_therapy.devices.inputs.serial.calibrate`): the steps and what was read on
stderr, Enter on stdin to go on, on a fixed timer when stdin is not a terminal."""

from __future__ import annotations

import sys
import time

from ..devices.inputs.serial import calibrate
from ..errors import BadInput


def console_prompt(stdin, out, wait_s=3.0):
    """The ``prompt`` of `calibrate` on a console: on a terminal, wait for Enter; otherwise
    (scripts, tests) go on after ``wait_s`` seconds."""
    try:
        interactive = stdin.isatty()
    except (AttributeError, ValueError):
        interactive = False

    def prompt(text):
        if interactive:
            out.write(f"{text}\n  Press Enter when ready. ")
            out.flush()
            if stdin.readline() == "":
                raise BadInput("calibration cancelled (end of input); nothing saved")
        else:
            out.write(f"{text}\n  (stdin is not a terminal: going on in {wait_s:g} s)\n")
            out.flush()
            time.sleep(wait_s)
    return prompt


def run_calibrate_command(port_spec, *, stdin=None, out=None, step_wait_s=3.0, **options):
    """``bullet-therapy calibrate serial:PORT|serial:auto``: prompts on stderr, Enter on stdin
    (on a fixed ``step_wait_s`` timer when stdin is not a terminal). Returns the exit status 0;
    bad input (no board, port cannot be opened, a refused calibration) raises `BadInput`, which
    the CLI reports in one line with exit status 2. ``options`` go to `calibrate`."""
    stdin = sys.stdin if stdin is None else stdin
    out = sys.stderr if out is None else out
    calibrate(port_spec, prompt=console_prompt(stdin, out, step_wait_s), out=out, **options)
    return 0
