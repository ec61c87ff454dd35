"""What `bids` (the export) and `bids_import` (the reading back) share: the dataset's names,
channel groups, limits, and its error."""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import BadInput
from ..naming import sanitize_label
from .session_file import parse_session_name

BIDS_VERSION = "1.10.0"
#: The tracking system label: the robot's kinematics, from which every angle is computed.
TRACKSYS = "robot"

#: Largest TSV read back (a 4 h trial at 100 Hz, every channel, is about 400 MB of text).
MAX_BIDS_TSV_BYTES = 1 << 30
#: Largest JSON sidecar read back (a session's metadata and events are kilobytes).
MAX_BIDS_JSON_BYTES = 16 << 20
#: Largest map read back (the 4 deg grid is 0.6 MB; a 1 deg grid about 40 MB).
MAX_BIDS_NPY_BYTES = 256 << 20
#: Most sessions one dataset may hold (a study of the paper's size has a few hundred).
MAX_BIDS_SESSIONS = 100_000

_AXES = ("AR", "PE", "SE")
#: Channel groups of the motion recording: session array key -> channel name prefix.
_STATES = {"alpha_hat_deg": "alpha_hat", "alpha_true_deg": "alpha_true", "alpha_ref_deg": "alpha_ref"}
#: The button's table: column -> (session key, description). ``intensity`` is always written.
_BEH = {
    "intensity": "participant input i(t) in [0, 1]; n/a while the input device is faulted",
    "reference_intensity": "i_ref(alpha_hat(t)): the reference map interpolated at the estimated state",
    "felt_intensity": "the simulated patient's felt level at the true shoulder state",
}
#: Maps: session key -> desc label of the derivative.
_MAPS = {"map": "drawn", "reference_map": "reference", "true_discomfort_map": "true"}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?inf")


class BidsError(BadInput):
    """A BIDS dataset (or an export target) that cannot be used: ``"<file>: <field>: <what>"``."""


def _fail(path, field, what):
    raise BidsError(f"{path}: {field}: {what}" if field else f"{path}: {what}")


def _labels(session_path: Path, metadata) -> tuple:
    """(sub, task, run) of a session: from its BIDS-like file name, else from its metadata."""
    parsed = parse_session_name(session_path.name)
    if parsed:
        return parsed
    try:
        return (sanitize_label(metadata["participant"], "participant"), sanitize_label(metadata["task"], "task"),
                int(metadata["run"]))
    except ValueError as e:
        _fail(session_path, "metadata", str(e))


def _check_labels(path, labels, metadata, where=None):
    """A session's labels (sub, task, run: from a file name) must be its metadata's
    (participant, task, run), else BidsError naming ``where`` (default ``path``) and the field:
    a renamed file, or a SourcePath edited to match one, holds another run than it says."""
    for field, got, key in zip(("sub", "task", "run"), labels, ("participant", "task", "run")):
        want = metadata[key]
        if str(got) != str(want):
            _fail(where or path, f"{field}-{got}", f"the name says {field}-{got}, but the session it holds is "
                                                   f"{field}-{want} (metadata.{key}); a renamed file")
