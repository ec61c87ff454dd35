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
import os
from pathlib import Path

import numpy as np

from .. import __version__
from .atomic import write_atomic
from ..beeps import BEEP_S
from ..compensation import is_derived
from .session_file import SCHEMA, SCORE_KEYS, read_session

from .bids_layout import (_AXES, _BEH, _MAPS, _STATES, BIDS_VERSION, MAX_BIDS_JSON_BYTES,  # noqa: F401
                          MAX_BIDS_NPY_BYTES, MAX_BIDS_SESSIONS, MAX_BIDS_TSV_BYTES, TRACKSYS, BidsError,
                          _check_labels, _fail, _labels)
from .bids_import import import_bids  # noqa: F401 - the reading side, kept apart for size

__all__ = ["BIDS_VERSION", "TRACKSYS", "BidsError", "export_bids", "import_bids",
           "MAX_BIDS_TSV_BYTES", "MAX_BIDS_JSON_BYTES", "MAX_BIDS_NPY_BYTES",
           "MAX_BIDS_SESSIONS"]

_STATE_TEXT = {
    "alpha_hat": "estimated shoulder state, from the robot's end-effector pose",
    "alpha_true": "ground-truth shoulder state of the simulated arm",
    "alpha_ref": "the robot's reference (trajectory) in shoulder space (compliant mode: the person's own path)",
}
_AXIS_TEXT = {"AR": "axial rotation", "PE": "plane of elevation", "SE": "elevation"}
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


def export_bids(path, out, skipped=None) -> list:
    """Write the session file ``path``, or every session under the study folder ``path``, as
    the BIDS dataset ``out`` (a new or empty folder); returns the session files exported.

    Every session is read (and checked) before anything is written; a bad one raises
    SessionFileError naming it, two sessions with the same subject, task and run BidsError.
    In a folder, the copies `analyze` makes (`compensation.is_derived`: delay- or gain-compensated,
    corrected; e.g. a report written into the study folder, as the README's tour does) are not
    recordings and are left out, appended to ``skipped`` when given. The dataset is written
    into a hidden folder beside ``out`` and renamed to ``out`` at the end (`_write_dataset`),
    so that a failed export (a full disk) leaves nothing that looks complete.
    """
    path, out = Path(path), Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        _fail(out, "--bids", "exists and is not an empty folder; export into a new folder")
    sessions, taken = [], {}
    for p, rel in _find_sessions(path):
        s = read_session(p)
        if path.is_dir() and is_derived(s.metadata):
            if skipped is not None:
                skipped.append(p)
            continue
        if s.n_samples == 0:
            # BIDS allows no empty recording file, and a session without samples has nothing to share
            _fail(p, "t", "no samples: BIDS has no place for an empty recording (move this file away)")
        labels = _labels(p, s.metadata)
        _check_labels(p, labels, s.metadata)
        if labels in taken:
            _fail(p, None, f"same subject, task and run as {taken[labels]} (sub-{labels[0]} task-{labels[1]} "
                           f"run-{labels[2]}); BIDS needs one recording per run")
        taken[labels] = p
        sessions.append((s, labels, rel))
    if not sessions:
        _fail(path, None, "only copies made by analyze (delay- or gain-compensated) in this folder; "
                          "export the trials' folder")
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
    _write_dataset(files, out)
    return [s.path for s, _, _ in sessions]


def _write_dataset(files, out):
    """Write ``files`` (relative path -> text or bytes) into a new hidden folder beside
    ``out``, then rename it to ``out`` (which is absent or an empty folder). On any failure the
    hidden folder is removed and nothing is left at ``out``: a retry starts afresh."""
    import shutil
    import tempfile

    from .atomic import current_umask

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
        tmp.chmod(0o777 & ~current_umask())        # mkdtemp's 0700: the dataset is for colleagues too
    except OSError as e:
        _fail(out, "--bids", f"cannot create a folder beside it ({e.strerror or e})")
    try:
        for rel, data in files.items():
            target = tmp / rel
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(target, data)
            except OSError as e:
                _fail(out / rel, None, f"cannot write ({e.strerror or e}); nothing was left at {out}")
        try:
            os.replace(tmp, out)            # onto an empty folder too, on POSIX
        except OSError:
            if not (out.is_dir() and not any(out.iterdir())):
                raise
            out.rmdir()                     # Windows renames onto nothing only
            os.replace(tmp, out)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        _fail(out, "--bids", f"cannot rename the finished dataset into place ({e.strerror or e})")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
