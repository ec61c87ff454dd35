"""``bullet-therapy export PATH --bids DIR`` and ``bullet-therapy import-bids DIR --out D``.

A session file, or every session of a study folder, becomes a BIDS 1.10 dataset that the
official validator accepts, and that `import_bids` turns back into the same session files
(the same arrays bit for bit, the same metadata)::

    DIR/dataset_description.json, participants.tsv, participants.json, README
    DIR/sub-<id>/motion/sub-<id>_task-<T>_tracksys-robot_run-<k>_motion.tsv     no header
                        ..._tracksys-robot_run-<k>_channels.tsv                 one row per column
                        ..._tracksys-robot_run-<k>_motion.json                  SamplingFrequency, ...
                        sub-<id>_task-<T>_run-<k>_events.tsv (+ .json)         beeps, stops, holds, ...
    DIR/sub-<id>/beh/sub-<id>_task-<T>_run-<k>_beh.tsv (+ .json)               the button, i(t)
    DIR/derivatives/bullet_therapy/dataset_description.json                    DatasetType derivative
    DIR/derivatives/bullet_therapy/sub-<id>/motion/
        sub-<id>_task-<T>_tracksys-robot_run-<k>_desc-<drawn|reference|true>_discomfortmap.npy (+ .json)

The motion recording holds the session clock (a ``LATENCY`` channel, s) and the shoulder
angles (``JNTANG``, deg): ``alpha_hat`` always, ``alpha_true`` and ``alpha_ref`` where the
session has them (a channel group that is NaN throughout is left out and reads back NaN).
The button's table holds ``intensity`` and, where present, ``reference_intensity`` and
``felt_intensity``. Numbers are written with Python's ``repr`` (the shortest text that reads
back as the same float64) and missing values as ``n/a``, so nothing is rounded.

What BIDS has no place for goes where a BIDS reader still finds it: the session's full
metadata, its schema, scores and source path in the motion sidecar under ``BulletTherapy``
(sidecars may carry extra keys), the maps and their grid under ``derivatives/``.

Everything read back is checked before anything is written: a missing file, a broken TSV, a
wrong sidecar is one line naming the file and the field (`BidsError`, a
:class:`~bullet_therapy.errors.BadInput`: exit status 2).
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path, PurePosixPath

import numpy as np

from . import __version__
from .atomic import write_atomic
from .beeps import BEEP_S
from .errors import EXIT_OK, BadInput
from .naming import sanitize_label
from .session_file import (SCHEMA, SCORE_KEYS, SessionFileError, parse_session_name,
                           read_session, validate_arrays, validate_metadata, write_session)
from .tasks import read_small_bytes, read_small_text

__all__ = ["BIDS_VERSION", "TRACKSYS", "BidsError", "export_bids", "import_bids", "run_export_bids",
           "run_import_bids", "MAX_BIDS_TSV_BYTES", "MAX_BIDS_JSON_BYTES", "MAX_BIDS_NPY_BYTES",
           "MAX_BIDS_SESSIONS"]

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
_STATE_TEXT = {
    "alpha_hat": "estimated shoulder state, from the robot's end-effector pose",
    "alpha_true": "ground-truth shoulder state of the simulated arm",
    "alpha_ref": "the robot's reference (trajectory) in shoulder space (compliant mode: the person's own path)",
}
_AXIS_TEXT = {"AR": "axial rotation", "PE": "plane of elevation", "SE": "elevation"}
#: The button's table: column -> (session key, description). ``intensity`` is always written.
_BEH = {
    "intensity": "participant input i(t) in [0, 1]; n/a while the input device is faulted",
    "reference_intensity": "i_ref(alpha_hat(t)): the reference map interpolated at the estimated state",
    "felt_intensity": "the simulated patient's felt level at the true shoulder state",
}
#: Maps: session key -> desc label of the derivative.
_MAPS = {"map": "drawn", "reference_map": "reference", "true_discomfort_map": "true"}
_MAP_METHOD = {
    "drawn": ("Drawn by the participant, paper eqs. 2-4: every logged sample with a finite input draws "
              "f(alpha) = i * prod_j exp(-0.5 ((alpha_j - alpha_hat_j) / sigma_j)^2), sigma = i * WidthsDeg / 4, "
              "and I = max(I, f); i is the input at t + DelayCompensationS, divided by GainCompensation and "
              "clipped to [0, 1]."),
    "reference": ("The task's reference map: the maximum over the task's discomfort clouds (paper eq. 3, "
                  "each cloud's own widths), at every grid node; all zeros in free mode."),
    "true": ("A simulated patient's latent discomfort field (the maximum over the patient's clouds) at "
             "every grid node, exact, not drawn; NaN for anyone but a simulated patient."),
}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?inf")


class BidsError(BadInput):
    """A BIDS dataset (or an export target) that cannot be used: ``"<file>: <field>: <what>"``."""


def _fail(path, field, what):
    raise BidsError(f"{path}: {field}: {what}" if field else f"{path}: {what}")


# --------------------------------------------------------------------------- writing

def _fmt(v) -> str:
    """Shortest text that reads back as the same float64; NaN is BIDS's ``n/a``."""
    v = float(v)
    if v != v:
        return "n/a"
    return repr(v)


def _tsv(header, columns) -> str:
    """TSV text of equal-length ``columns`` (``header`` None: no header row, as motion wants)."""
    lines = [] if header is None else ["\t".join(header)]
    if columns:
        for row in zip(*[[_fmt(v) for v in c] for c in columns]):
            lines.append("\t".join(row))
    return "\n".join(lines) + "\n" if lines else ""


def _json(data) -> str:
    return json.dumps(data, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def _score(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _present(a) -> bool:
    return bool(np.any(~np.isnan(a)))


def _names(sub, task, run):
    """File name stems of one session: (motion stem, run stem)."""
    base = f"sub-{sub}_task-{task}"
    return f"{base}_tracksys-{TRACKSYS}_run-{run}", f"{base}_run-{run}"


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


def _events_rows(s) -> list:
    """(onset, duration, trial_type, detail) of the beeps and the session's logged events."""
    rows = [(float(t), BEEP_S, "beep", "n/a") for t in s.beep_onsets]
    events = s.metadata["events"]
    ends = {"pause": "resume", "input_fault": "input_restored"}
    for i, ev in enumerate(events):
        duration = 0.0
        # A pause or a fault lasts until its matching end event, when the log has one.
        end = ends.get(ev["kind"])
        if end:
            later = [e["t"] for e in events[i + 1:] if e["kind"] == end and e["t"] >= ev["t"]]
            duration = float(later[0] - ev["t"]) if later else 0.0
        detail = ev["detail"]
        detail = "n/a" if detail in (None, "") else detail if isinstance(detail, str) else json.dumps(detail)
        # A TSV field cannot hold a tab or a newline.
        detail = " ".join(detail.split())
        rows.append((float(ev["t"]), duration, ev["kind"], detail))
    rows.sort(key=lambda r: r[0])
    return rows


def _session_files(s, sub, task, run, source_rel) -> dict:
    """Every file of one session: relative path (POSIX) -> text or bytes."""
    motion_stem, run_stem = _names(sub, task, run)
    meta = s.metadata
    files = {}
    mdir, bdir = f"sub-{sub}/motion", f"sub-{sub}/beh"
    ddir = f"derivatives/bullet_therapy/sub-{sub}/motion"

    # motion: the clock, then each state group that exists
    columns, channels = [s.t], [("t", "n/a", "LATENCY", "n/a", "s", "session clock: time since the session start")]
    groups = []
    for key, prefix in _STATES.items():
        a = s.arrays[key]
        if key == "alpha_hat_deg" or _present(a):
            groups.append(prefix)
            for j, ax in enumerate(_AXES):
                columns.append(a[:, j])
                channels.append((f"{prefix}_{ax}", "n/a", "JNTANG", f"{meta['side']}_shoulder", "deg",
                                 f"{_STATE_TEXT[prefix]}: {_AXIS_TEXT[ax]} ({ax}), ISB Y-X'-Y''"))
    files[f"{mdir}/{motion_stem}_motion.tsv"] = _tsv(None, columns)
    files[f"{mdir}/{motion_stem}_channels.tsv"] = "".join(
        "\t".join(r) + "\n" for r in [("name", "component", "type", "tracked_point", "units", "description")]
        + channels)
    n = s.n_samples
    duration = float(s.t[-1] - s.t[0]) if n else 0.0
    files[f"{mdir}/{motion_stem}_motion.json"] = _json({
        "TaskName": task,
        "TaskDescription": f"bullet_therapy task {meta['task']!r}: robotic shoulder physiotherapy (simulated)",
        "SamplingFrequency": 1.0 / float(meta["t_s"]),
        "TrackingSystemName": "simulated KUKA LBR iiwa 7 R800 (PyBullet), shoulder state from its kinematics",
        "Manufacturer": "bullet_therapy (simulation)",
        "SoftwareVersions": str(meta.get("version") or __version__),
        "MotionChannelCount": len(channels),
        "JNTANGChannelCount": 3 * len(groups),
        "LATENCYChannelCount": 1,
        "TrackedPointsCount": 1,
        # no other kind of channel (the validator recommends stating each count)
        **{f"{kind}ChannelCount": 0 for kind in ("ACCEL", "ANGACC", "ANGVEL", "GYRO", "MAGN", "MISC", "ORNT",
                                                  "POS", "VEL")},
        "RecordingDuration": duration,
        "MissingValues": "n/a",
        # the clock's own rate (a number, or left out: one sample has none)
        **({"SamplingFrequencyEffective": float((n - 1) / duration)} if n > 1 and duration > 0 else {}),
        # What BIDS has no field for, so that import-bids rebuilds the session file exactly.
        "BulletTherapy": {
            "Schema": SCHEMA,
            "SourcePath": source_rel,
            "Scores": {k: _score(s.arrays[k]) for k in SCORE_KEYS},
            "Metadata": meta,
        },
    })

    # events: beeps (tau_0 long), protective stops, holds, faults, pauses
    ev = _events_rows(s)
    files[f"{mdir}/{run_stem}_events.tsv"] = "onset\tduration\ttrial_type\tdetail\n" + "".join(
        f"{_fmt(o)}\t{_fmt(d)}\t{k}\t{x}\n" for o, d, k, x in ev)
    files[f"{mdir}/{run_stem}_events.json"] = _json({
        "onset": {"Description": "time since the session start (the motion recording's LATENCY clock)",
                  "Units": "s"},
        "duration": {"Description": "a beep lasts tau_0 = 0.3 s; a pause or an input fault until its end "
                                    "event; other events are instants (0)", "Units": "s"},
        "trial_type": {"Description": "what happened",
                       "Levels": {"beep": "a 1 kHz beep started (paper eq. 8)",
                                  "protective_stop": "the robot stopped (Escape, a limit, a fault)",
                                  "discomfort_hold": "the robot held: the input stayed at or above the stop level",
                                  "input_fault": "the input device stopped reporting",
                                  "input_restored": "the input device reports again",
                                  "pause": "logging paused", "resume": "logging resumed"}},
        "detail": {"Description": "the event's detail as logged (text or JSON)"},
    })

    # the button
    bcols = ["t"] + [k for k in _BEH if k == "intensity" or _present(s.arrays[k])]
    files[f"{bdir}/{run_stem}_beh.tsv"] = _tsv(bcols, [s.t] + [s.arrays[k] for k in bcols[1:]])
    beh = {"TaskName": task,
           "TaskDescription": f"bullet_therapy task {meta['task']!r}: the participant's discomfort button",
           "SamplingFrequency": 1.0 / float(meta["t_s"]),
           "t": {"Description": "session clock: time since the session start", "Units": "s"}}
    for k in bcols[1:]:
        beh[k] = {"Description": _BEH[k], "Units": "arbitrary (0: none, 1: the most)"}
    files[f"{bdir}/{run_stem}_beh.json"] = _json(beh)

    # the maps
    for key, desc in _MAPS.items():
        stem = f"{ddir}/{motion_stem}_desc-{desc}_discomfortmap"
        files[f"{stem}.npy"] = _npy_bytes(s.arrays[key])
        files[f"{stem}.json"] = _json({
            "Description": f"discomfort map ({desc}) on the shoulder-state grid",
            "Axes": list(_AXES),
            "AxesDescription": {ax: _AXIS_TEXT[ax] for ax in _AXES},
            "Units": "deg",
            "Grid": {ax: [float(v) for v in s.arrays[k]] for ax, k in zip(_AXES, ("ar_deg", "pe_deg", "se_deg"))},
            "Shape": list(s.arrays[key].shape),
            "Values": "discomfort in [0, 1]; NaN where the quantity does not exist",
            "WidthsDeg": meta["widths_deg"],
            "SupportThreshold": meta["support_threshold"],
            "DelayCompensationS": meta["delay_compensation_s"],
            "GainCompensation": meta["gain_compensation"],
            "Method": _MAP_METHOD[desc],
            "Sources": [f"bids::{mdir}/{motion_stem}_motion.tsv", f"bids::{bdir}/{run_stem}_beh.tsv"],
        })
    return files


def _npy_bytes(a) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, np.asarray(a, dtype="<f8"), allow_pickle=False)
    return buf.getvalue()


def _find_sessions(path: Path) -> list:
    """``path`` itself (a session file) or every session file under it (hidden ones left out)."""
    if path.is_dir():
        found = sorted(p for p in path.rglob("*.npz")
                       if p.is_file() and not any(part.startswith(".") for part in p.relative_to(path).parts))
        if not found:
            _fail(path, None, "no session file (*.npz) in this folder")
        return [(p, p.relative_to(path).as_posix()) for p in found]
    if not path.exists():
        _fail(path, None, "no such file or folder")
    return [(path, path.name)]


def export_bids(path, out) -> list:
    """Write the session file ``path``, or every session under the study folder ``path``, as
    the BIDS dataset ``out`` (a new or empty folder); returns the session files exported.

    Every session is read (and checked) before anything is written; a bad one raises
    SessionFileError naming it, two sessions with the same subject, task and run BidsError.
    """
    path, out = Path(path), Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        _fail(out, "--bids", "exists and is not an empty folder; export into a new folder")
    sessions, taken = [], {}
    for p, rel in _find_sessions(path):
        s = read_session(p)
        if s.n_samples == 0:
            # BIDS allows no empty recording file, and a session without samples has nothing to share
            _fail(p, "t", "no samples: BIDS has no place for an empty recording (move this file away)")
        labels = _labels(p, s.metadata)
        if labels in taken:
            _fail(p, None, f"same subject, task and run as {taken[labels]} (sub-{labels[0]} task-{labels[1]} "
                           f"run-{labels[2]}); BIDS needs one recording per run")
        taken[labels] = p
        sessions.append((s, labels, rel))
    files = {
        "dataset_description.json": _json({
            "Name": f"bullet_therapy sessions ({path.name})", "BIDSVersion": BIDS_VERSION, "DatasetType": "raw",
            "License": "CC0",
            "GeneratedBy": [{"Name": "bullet_therapy", "Version": __version__,
                             "Description": "bullet-therapy export --bids"}]}),
        "README": ("Robotic shoulder physiotherapy sessions (simulated KUKA LBR iiwa 7 R800, PyBullet), "
                   "exported by bullet_therapy.\n\nmotion/: the shoulder state [AR, PE, SE] in degrees (ISB), "
                   "estimated, true and reference; beh/: the participant's discomfort button; events: beeps, "
                   "stops, holds, faults, pauses; derivatives/bullet_therapy/: the discomfort maps (.npy) with "
                   "their grids.\n`bullet-therapy import-bids DIR --out D` rebuilds the session files.\n"),
        "participants.json": _json({"participant_id": {"Description": "participant (sub-<label>)"}}),
        "derivatives/bullet_therapy/dataset_description.json": _json({
            "Name": "bullet_therapy discomfort maps", "BIDSVersion": BIDS_VERSION, "DatasetType": "derivative",
            "GeneratedBy": [{"Name": "bullet_therapy", "Version": __version__,
                             "Description": "discomfort maps, paper eqs. 2-4 (see each map's sidecar)"}]}),
    }
    subjects = sorted({labels[0] for _, labels, _ in sessions})
    files["participants.tsv"] = "participant_id\n" + "".join(f"sub-{s}\n" for s in subjects)
    for s, (sub, task, run), rel in sessions:
        files.update(_session_files(s, sub, task, run, rel))
    for rel, data in files.items():
        target = out / rel
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(target, data)
        except OSError as e:
            _fail(target, None, f"cannot write ({e.strerror or e})")
    return [s.path for s, _, _ in sessions]


def run_export_bids(path, out, stream=None):
    """``bullet-therapy export PATH --bids DIR``: returns the exit status (0)."""
    done = export_bids(path, out)
    print(f"{out}  BIDS dataset of {len(done)} session(s)", file=stream or sys.stdout)
    return EXIT_OK


# --------------------------------------------------------------------------- reading

def _read_json(path, what):
    text = read_small_text(path, MAX_BIDS_JSON_BYTES, what, BidsError)

    def refuse(name):
        raise ValueError(f"{name} is not valid JSON")

    try:
        data = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as e:
        _fail(path, "(JSON)", f"line {e.lineno} column {e.colno}: {e.msg}")
    except RecursionError:
        _fail(path, "(JSON)", f"nested too deeply to be a {what}")
    except ValueError as e:
        _fail(path, "(JSON)", str(e).splitlines()[0])
    if not isinstance(data, dict):
        _fail(path, "(top level)", "expected a JSON object")
    return data


def _get(d, key, path, kind, what):
    if key not in d:
        _fail(path, key, "missing")
    v = d[key]
    if not isinstance(v, kind) or isinstance(v, bool):
        _fail(path, key, f"expected {what}, got {json.dumps(v)[:60]}")
    return v


def _read_tsv(path, header: bool, what, width=None):
    """(header or None, rows of fields) of a TSV file: a tab-separated table, every row
    ``width`` fields wide (default: as wide as the header, or the first row)."""
    text = read_small_text(path, MAX_BIDS_TSV_BYTES, what, BidsError)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    rows = [line.rstrip("\r").split("\t") for line in lines]
    head = None
    if header:
        if not rows:
            _fail(path, "(header)", "missing: the file is empty")
        head = rows.pop(0)
    if width is None:
        width = len(head) if head is not None else (len(rows[0]) if rows else 0)
    for i, r in enumerate(rows):
        if len(r) != width:
            _fail(path, f"line {i + 1 + header}", f"{len(r)} fields, expected {width}"
                  + (f" (one per channel of {path.name.replace('_motion.tsv', '_channels.tsv')})"
                     if not header else ""))
    return head, rows


def _numbers(path, rows, col, name, line0):
    """Column ``col`` of ``rows`` as float64: numbers or ``n/a`` (NaN)."""
    out = np.empty(len(rows))
    for i, r in enumerate(rows):
        text = r[col]
        if text == "n/a":
            out[i] = np.nan
        elif _NUMBER.fullmatch(text):
            out[i] = float(text)
        else:
            _fail(path, f"line {i + line0} column {name}", f"expected a number or n/a, got {text[:40]!r}")
    return out


def _safe_rel(value, path):
    """A session file's path relative to the output folder: no escape, no hidden part."""
    if not isinstance(value, str) or not value or "\\" in value or "\x00" in value:
        _fail(path, "BulletTherapy.SourcePath", f"expected a relative path, got {json.dumps(value)[:60]}")
    p = PurePosixPath(value)
    if p.is_absolute() or any(part in ("", ".", "..") or part.startswith(".") for part in p.parts) \
            or p.suffix != ".npz" or len(p.parts) > 16:
        _fail(path, "BulletTherapy.SourcePath", f"expected a relative path to a .npz file, got {value[:60]!r}")
    return p


def _read_map(path_npy: Path, axes_ref):
    """One derivative map and its sidecar's grid; the grid must agree with ``axes_ref`` when given."""
    side = _read_json(path_npy.with_suffix(".json"), "map sidecar")
    where = path_npy.with_suffix(".json")
    axes = _get(side, "Axes", where, list, "a list")
    if axes != list(_AXES):
        _fail(where, "Axes", f"expected {list(_AXES)}, got {json.dumps(axes)[:60]}")
    grid = _get(side, "Grid", where, dict, "an object {AR, PE, SE}")
    out = []
    for ax in _AXES:
        v = grid.get(ax)
        if not (isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  for x in v)):
            _fail(where, f"Grid.{ax}", "expected a non-empty list of numbers")
        a = np.array(v, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
            _fail(where, f"Grid.{ax}", "grid axis must be finite and strictly increasing")
        out.append(a)
    if axes_ref is not None and not all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(out, axes_ref)):
        _fail(where, "Grid", "differs from the grid of the session's other maps")
    data = read_small_bytes(path_npy, MAX_BIDS_NPY_BYTES, "map (.npy)", BidsError)
    import io

    try:
        m = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - a damaged .npy (any reason) must be one line
        _fail(path_npy, None, f"not a readable .npy array ({type(e).__name__}: {str(e)[:80]})")
    if not isinstance(m, np.ndarray) or m.dtype.kind not in "fiu":
        _fail(path_npy, None, f"expected a real numeric array, got {getattr(m, 'dtype', type(m).__name__)}")
    shape = tuple(a.size for a in out)
    if m.shape != shape:
        _fail(path_npy, None, f"shape {m.shape} does not match the sidecar's grid {shape}")
    return m.astype(np.float64), out


def _read_session_bids(root: Path, motion_json: Path):
    """(relative path, arrays, metadata) of the session whose motion sidecar is ``motion_json``."""
    side = _read_json(motion_json, "motion sidecar")
    bt = _get(side, "BulletTherapy", motion_json, dict, "an object (written by bullet-therapy export --bids)")
    schema = _get(bt, "Schema", motion_json, str, "a string")
    if schema != SCHEMA:
        _fail(motion_json, "BulletTherapy.Schema", f"unsupported {schema[:60]!r} (expected {SCHEMA!r})")
    rel = _safe_rel(bt.get("SourcePath"), motion_json)
    meta = validate_metadata(_get(bt, "Metadata", motion_json, dict, "an object"), f"{motion_json}: BulletTherapy")
    scores = _get(bt, "Scores", motion_json, dict, "an object")
    fs = side.get("SamplingFrequency")
    if not (isinstance(fs, (int, float)) and not isinstance(fs, bool) and fs > 0):
        _fail(motion_json, "SamplingFrequency", f"expected a positive number, got {json.dumps(fs)[:60]}")

    stem = motion_json.name[: -len("_motion.json")]
    m = re.fullmatch(rf"(sub-[A-Za-z0-9]+)_(task-[A-Za-z0-9]+)_tracksys-{TRACKSYS}_(run-\d+)", stem)
    if not m:
        _fail(motion_json, None, f"not a sub-<id>_task-<T>_tracksys-{TRACKSYS}_run-<k>_motion.json name")
    run_stem = f"{m.group(1)}_{m.group(2)}_{m.group(3)}"
    mdir = motion_json.parent

    # motion: the channels say what each column is
    ch_path = mdir / f"{stem}_channels.tsv"
    head, ch_rows = _read_tsv(ch_path, True, "channels table")
    if "name" not in head or "units" not in head:
        _fail(ch_path, "(header)", "needs the columns name and units")
    names = [r[head.index("name")] for r in ch_rows]
    if len(set(names)) != len(names):
        _fail(ch_path, "name", "a channel is listed twice")
    known = ["t"] + [f"{p}_{ax}" for p in _STATES.values() for ax in _AXES]
    for i, name in enumerate(names):
        if name not in known:
            _fail(ch_path, f"line {i + 2} name", f"unknown channel {name[:40]!r} (expected {', '.join(known)})")
        unit, wanted = ch_rows[i][head.index("units")], "s" if name == "t" else "deg"
        if unit != wanted:
            _fail(ch_path, f"line {i + 2} units", f"{name}: expected {wanted}, got {unit[:20]!r}")
    for need in ["t"] + [f"alpha_hat_{ax}" for ax in _AXES]:
        if need not in names:
            _fail(ch_path, "name", f"channel {need} missing")
    mo_path = mdir / f"{stem}_motion.tsv"
    _, rows = _read_tsv(mo_path, False, "motion recording", width=len(names))
    col = {name: _numbers(mo_path, rows, i, name, 1) for i, name in enumerate(names)}
    n = len(rows)
    arrays = {"t": col["t"]}
    for key, prefix in _STATES.items():
        group = [f"{prefix}_{ax}" for ax in _AXES]
        if any(g in col for g in group) and not all(g in col for g in group):
            _fail(ch_path, "name", f"{prefix}: give all of {', '.join(group)} or none")
        arrays[key] = np.column_stack([col[g] for g in group]) if group[0] in col else np.full((n, 3), np.nan)

    # the button
    beh_path = root / m.group(1) / "beh" / f"{run_stem}_beh.tsv"
    bhead, brows = _read_tsv(beh_path, True, "button table")
    if "t" not in bhead or "intensity" not in bhead:
        _fail(beh_path, "(header)", "needs the columns t and intensity")
    for c in bhead:
        if c != "t" and c not in _BEH:
            _fail(beh_path, "(header)", f"unknown column {c[:40]!r} (expected t, {', '.join(_BEH)})")
    if len(brows) != n:
        _fail(beh_path, "(rows)", f"{len(brows)} samples, but {mo_path.name} has {n}")
    bcol = {c: _numbers(beh_path, brows, i, c, 2) for i, c in enumerate(bhead)}
    if not np.array_equal(bcol["t"], arrays["t"]):
        _fail(beh_path, "column t", f"differs from the clock of {mo_path.name}")
    for k in _BEH:
        arrays[k] = bcol[k] if k in bcol else np.full(n, np.nan)

    # beeps
    ev_path = mdir / f"{run_stem}_events.tsv"
    ehead, erows = _read_tsv(ev_path, True, "events table")
    if ehead[:3] != ["onset", "duration", "trial_type"]:
        _fail(ev_path, "(header)", "expected onset, duration, trial_type first")
    onsets = _numbers(ev_path, erows, 0, "onset", 2)
    kinds = [r[2] for r in erows]
    beeps = onsets[[k == "beep" for k in kinds]] if erows else np.zeros(0)
    if not np.all(np.isfinite(beeps)):
        _fail(ev_path, "column onset", "a beep's onset must be a number")
    arrays["beep_onsets"] = beeps

    # scores
    for k in SCORE_KEYS:
        v = scores.get(k, "missing")
        if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)):
            _fail(motion_json, f"BulletTherapy.Scores.{k}", f"expected a number or null, got {json.dumps(v)[:60]}")
        arrays[k] = np.float64(np.nan if v is None else v)

    # maps
    ddir = root / "derivatives" / "bullet_therapy" / m.group(1) / "motion"
    axes = None
    for key, desc in _MAPS.items():
        arrays[key], axes = _read_map(ddir / f"{stem}_desc-{desc}_discomfortmap.npy", axes)
    for k, a in zip(("ar_deg", "pe_deg", "se_deg"), axes):
        arrays[k] = a
    arrays = validate_arrays(arrays, motion_json)
    return rel, arrays, meta


def import_bids(directory, out) -> list:
    """Rebuild the session files of the BIDS dataset ``directory`` (written by `export_bids`)
    under ``out``, each at its original relative path; returns the paths written.

    Every session is read and checked before the first is written; an existing file is never
    overwritten (SessionFileError, exit status 2).
    """
    root, out = Path(directory), Path(out)
    if not root.is_dir():
        _fail(root, None, "no such folder (expected a BIDS dataset)")
    _read_json(root / "dataset_description.json", "dataset description")
    sidecars = sorted(root.glob(f"sub-*/motion/sub-*_tracksys-{TRACKSYS}_*_motion.json"))
    if not sidecars:
        _fail(root, None, f"no sub-*/motion/*_tracksys-{TRACKSYS}_*_motion.json: not a dataset written by "
                          "bullet-therapy export --bids")
    if len(sidecars) > MAX_BIDS_SESSIONS:
        _fail(root, None, f"{len(sidecars):,} sessions; a dataset holds at most {MAX_BIDS_SESSIONS:,}")
    sessions, seen = [], {}
    for sc in sidecars:
        rel, arrays, meta = _read_session_bids(root, sc)
        if rel in seen:
            _fail(sc, "BulletTherapy.SourcePath", f"{rel} is also the source of {seen[rel]}")
        seen[rel] = sc
        sessions.append((rel, arrays, meta))
    targets = [out.joinpath(*rel.parts) for rel, _, _ in sessions]
    for target in targets:       # all or nothing: refuse before the first file is written
        if target.exists():
            raise SessionFileError(target, None, "file exists; a session is never overwritten")
    written = []
    for target, (rel, arrays, meta) in zip(targets, sessions):
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            written.append(write_session(target, arrays, meta))
        except OSError as e:
            _fail(target, None, f"cannot write ({e.strerror or e})")
    return written


def run_import_bids(directory, out, stream=None):
    """``bullet-therapy import-bids DIR --out D``: returns the exit status (0)."""
    done = import_bids(directory, out)
    print(f"{out}  {len(done)} session file(s) rebuilt from {directory}", file=stream or sys.stdout)
    return EXIT_OK
