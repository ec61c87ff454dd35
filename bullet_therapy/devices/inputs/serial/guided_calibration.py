"""The guided two-step calibration of one board: release the button (rest), press it fully
(full); the result is saved per board (`calibration.save_calibration`).

The procedure talks to the person through what its caller passes in: ``prompt(text)`` shows
a step and returns when they are ready, ``out.write`` gets the rest of the talk. The command
(`bullet_therapy.commands.calibrate`, on the terminal) and the GUI (dialogs) each pass theirs.
"""

from __future__ import annotations

import time

from ....errors import BadInput
from .calibration import DEFAULT_CALIBRATION, MIN_SPAN, Calibration, save_calibration
from .port import resolve_port
from .potentiometer import PotentiometerInput


def _median(values):
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2


def _collect(source, seconds, what):
    start = time.monotonic()
    time.sleep(seconds)
    values = [r[2] for r in source.recent(since=start)]
    expected = int(100 * seconds)
    if len(values) < max(5, expected // 4):
        raise BadInput(f"{source.name}: only {len(values)} readings in {seconds:g} s while "
                       f"reading the {what} (expected ~{expected}); check the cable and the sketch")
    v = sorted(values)
    spread = v[int(0.9 * (len(v) - 1))] - v[int(0.1 * (len(v) - 1))]
    return _median(values), spread, len(values)


def calibrate(port, *, prompt, out=None, collect_s=1.0, settle_s=0.2, min_span=MIN_SPAN,
              max_spread=40, save=True, config_path=None, **input_options):
    """Guided two-step calibration of one board; returns its `Calibration` (and saves it).

    Step 1, "release the button": ~``collect_s`` of readings -> rest (median); step 2, "press
    fully and hold": -> full (median). ``prompt(text)`` shows a step and returns when the
    person is ready; ``out`` (a stream, or None: say nothing) gets the rest of the talk.
    Refused (`BadInput`, nothing saved) when rest and full are less than ``min_span`` counts
    apart, or a step's readings moved by more than ``max_spread`` counts (10-90 % range).
    Saved under `port.board_key` in `calibration.calibration_path` (or ``config_path``)."""

    def say(text):
        if out is not None:
            out.write(text + "\n")
            out.flush()

    path = resolve_port(port)
    say(f"Calibrating serial:{path} (opening the port; the board may restart) ...")
    with PotentiometerInput(path, calibration=DEFAULT_CALIBRATION, config_path=config_path,
                            **input_options) as src:
        steps = (("rest", "Step 1 of 2: RELEASE the button (let it spring fully out) and keep "
                          "your hand off it."),
                 ("full press", "Step 2 of 2: PRESS the button FULLY in and hold it there."))
        found = {}
        for what, text in steps:
            prompt(text)
            time.sleep(settle_s)
            say(f"  reading the {what} for {collect_s:g} s: hold still ...")
            value, spread, n = _collect(src, collect_s, what)
            if spread > max_spread:
                raise BadInput(f"{src.name}: the {what} readings moved by {spread} counts (more "
                               f"than {max_spread}); hold the button still and calibrate again")
            say(f"  {what}: {value:g} ({n} readings, spread {spread} counts)")
            found[what] = value
        rest, full = found["rest"], found["full press"]
        if abs(full - rest) < min_span:
            raise BadInput(f"{src.name}: rest {rest:g} and full press {full:g} are only "
                           f"{abs(full - rest):g} counts apart (need at least {min_span}): check "
                           f"the wiring (ends to 5 V and GND, wiper to A0) and press fully; "
                           f"nothing saved")
        cal = Calibration(int(round(rest)), int(round(full)))
        key, description = src.key, src.description
    if save:
        info = {"port": path}
        if description:
            info["description"] = description
        where = save_calibration(key, cal, config_path, **info)
        say(f"Saved {key}: rest {cal.rest} -> 0 %, full {cal.full} -> 100 % in {where}")
    return cal

