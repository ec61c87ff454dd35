"""A board's calibration (rest and full-press readings) and the file it is saved in.

Calibrations are saved in ``calibration.json`` under ``$BULLET_THERAPY_CONFIG`` (a directory)
or ``$XDG_CONFIG_HOME/bullet_therapy`` (default ``~/.config/bullet_therapy``), keyed by the
board's USB serial number (or the port name when it has none, `port.board_key`); a board never
calibrated reads rest 0, full 1023 (`DEFAULT_CALIBRATION`). The guided two-step procedure that
measures them is `guided_calibration.calibrate`.
"""

from __future__ import annotations

import datetime
import json
import os
from dataclasses import dataclass
from pathlib import Path

from ....errors import BadInput
from ....storage.atomic import atomic_file
from .protocol import ADC_MAX

#: Calibration refuses rest and full readings closer than this (counts).
MIN_SPAN = 100

CALIBRATION_SCHEMA = "bullet_therapy.calibration/1"
CONFIG_ENV = "BULLET_THERAPY_CONFIG"


@dataclass(frozen=True)
class Calibration:
    """A board's rest (released) and full-press ADC readings; either may be the larger.

    >>> c = Calibration(rest=900, full=100)
    >>> c.intensity(900), c.intensity(500), c.intensity(0), c.intensity(1023)
    (0.0, 0.5, 1.0, 0.0)
    """

    rest: float = 0
    full: float = ADC_MAX

    def __post_init__(self):
        for field in ("rest", "full"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= ADC_MAX:
                raise BadInput(f"calibration: {field} = {v!r} is not a reading in 0..{ADC_MAX}")
        if self.rest == self.full:
            raise BadInput(f"calibration: rest and full are both {self.rest}")

    def intensity(self, adc):
        """The discomfort intensity of one reading: rest -> 0, full -> 1, linear, clipped."""
        x = (adc - self.rest) / (self.full - self.rest)
        return float(min(1.0, max(0.0, x)))


DEFAULT_CALIBRATION = Calibration(0, ADC_MAX)


def calibration_path():
    """Where calibrations live: ``$BULLET_THERAPY_CONFIG/calibration.json`` if that is set,
    else ``$XDG_CONFIG_HOME/bullet_therapy/calibration.json`` (``~/.config`` by default)."""
    root = os.environ.get(CONFIG_ENV)
    if root:
        return Path(root).expanduser() / "calibration.json"
    xdg = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(xdg) / "bullet_therapy" / "calibration.json"


def _load_boards(path):
    """The ``boards`` object of a calibration file ({} when there is no file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise BadInput(f"{path}: cannot read the calibration file ({e.strerror or e})") from None
    fix = "run `bullet-therapy calibrate serial:PORT` again, or delete the file"
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise BadInput(f"{path}: not a calibration file (bad JSON: {e}); {fix}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("boards"), dict):
        raise BadInput(f"{path}: not a calibration file (no \"boards\" object); {fix}")
    if doc.get("schema", CALIBRATION_SCHEMA) != CALIBRATION_SCHEMA:
        raise BadInput(f"{path}: schema {doc.get('schema')!r} is not {CALIBRATION_SCHEMA!r}; {fix}")
    return doc["boards"]


def load_calibration(key, path=None):
    """The saved `Calibration` of a board (see `board_key`), or None if it was never calibrated.

    A file that exists but cannot be used is `BadInput` naming the file and the entry."""
    path = Path(path) if path is not None else calibration_path()
    entry = _load_boards(path).get(key)
    if entry is None:
        return None
    try:
        cal = Calibration(entry["rest"], entry["full"])
    except (TypeError, KeyError, BadInput) as e:
        why = f"missing {e}" if isinstance(e, KeyError) else str(e)
        raise BadInput(f"{path}: boards[{key!r}]: {why}; calibrate the board again") from None
    if abs(cal.full - cal.rest) < MIN_SPAN:
        raise BadInput(f"{path}: boards[{key!r}]: rest {cal.rest} and full {cal.full} are less "
                       f"than {MIN_SPAN} counts apart; calibrate the board again")
    return cal


def save_calibration(key, calibration, path=None, **info):
    """Save a board's calibration (other boards' entries are kept), atomically; return the path.

    ``info`` (port, description, ...) is stored beside ``rest`` and ``full``."""
    path = Path(path) if path is not None else calibration_path()
    try:
        boards = dict(_load_boards(path))
    except BadInput:
        boards = {}                      # an unusable file is replaced by a good one
    boards[key] = {"rest": calibration.rest, "full": calibration.full, **info,
                   "calibrated_at": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
    doc = {"schema": CALIBRATION_SCHEMA, "boards": boards}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2, sort_keys=True)
            f.write("\n")
    except OSError as e:
        raise BadInput(f"{path}: cannot write the calibration file ({e.strerror or e})") from None
    return path
