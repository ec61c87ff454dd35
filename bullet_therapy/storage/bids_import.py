"""``bullet-therapy import-bids DIR --out D``: a dataset written by `bids_export.export_bids` back
into the same session files (`bids` describes the layout).

Nothing is taken on trust. Every session is read and checked before the first is written:

- the TSVs are streamed, line by line into preallocated arrays (a pass counts the lines
  first), so the peak memory is a small multiple of the arrays restored, not of the text
  (``bench/bench_import_bids.py`` measures it); a file over `PROGRESS_BYTES` shows the
  progress bar the caller gives (``import_bids(..., progress=)``);
- the file names (``sub-<id>``, ``task-<T>``, ``run-<k>``) must be what the export would have
  named the session they hold (from its ``SourcePath``, else its metadata), so a renamed file
  is refused;
- the clock must tick at ``SamplingFrequency`` (the motion sidecar's, which must be positive
  and agree with the metadata's ``t_s``): a clock in ms, whose steps are 1000 times too long,
  is refused.

A refusal is one line naming the file and the field (`bids_layout.BidsError`, exit status 2).
"""

from __future__ import annotations

import json
import re
from pathlib import Path, PurePosixPath

import numpy as np

from . import bids_layout as _bids
from .bids_layout import (_AXES, _BEH, _MAPS, _NUMBER, _STATES, TRACKSYS, BidsError, _check_labels, _fail,
                          _labels)
from ..json_input import NumberOutOfBounds, loads_bounded
from .session_file import (SCHEMA, SCORE_KEYS, SessionFileError, parse_session_name, validate_arrays,
                           validate_metadata, write_session)
from ..tasks import read_small_bytes, read_small_text
from .tsv_stream import read_numeric_tsv

__all__ = ["import_bids", "PROGRESS_BYTES"]

#: A TSV at least this large shows a progress bar while it is read.
PROGRESS_BYTES = 32 << 20
#: Largest channels or events table (read whole, as text: a 4 h trial's events are about
#: 2 MB); the motion and button tables are streamed up to `bids_layout.MAX_BIDS_TSV_BYTES`.
MAX_BIDS_TABLE_BYTES = 64 << 20
#: How far the clock's median step may stray from ``1 / SamplingFrequency`` (relative).
CLOCK_TOLERANCE = 0.01


# --------------------------------------------------------------------------- reading

def _read_json(path, what):
    text = read_small_text(path, _bids.MAX_BIDS_JSON_BYTES, what, BidsError)
    try:
        data = loads_bounded(text)
    except NumberOutOfBounds as e:
        _fail(path, e.field, e.what)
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
    """(header or None, rows of fields) of a small TSV file (channels, events: text read
    whole): a tab-separated table, every row ``width`` fields wide (default: as wide as the
    header, or the first row)."""
    limit = min(MAX_BIDS_TABLE_BYTES, _bids.MAX_BIDS_TSV_BYTES)
    text = read_small_text(path, limit, what, BidsError)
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


def _header(path, what):
    """The column names of a streamed table (its first line), before it is read."""
    head, _ = read_numeric_tsv(path, what, BidsError, _bids.MAX_BIDS_TSV_BYTES, header=True,
                               names=[], count=False)
    return head


def _stream(path, what, header, names=None, hint="", progress=None):
    return read_numeric_tsv(path, what, BidsError, _bids.MAX_BIDS_TSV_BYTES, header=header, names=names,
                            hint=hint, progress_bytes=PROGRESS_BYTES,
                            progress_label=f"import-bids {path.name}", progress=progress)


def _check_name(motion_json, m, rel, meta):
    """The file's sub/task/run must be what `bids_export.export_bids` names the session it holds
    (from its source file's name, else its metadata: `bids_layout._labels`), and the
    metadata's own (`bids_layout._check_labels`), so neither a renamed file nor a SourcePath
    edited to match it passes."""
    got = (m.group(1)[4:], m.group(2)[5:], int(m.group(3)[4:]))
    if parse_session_name(rel.name):
        want = _labels(Path(rel.name), meta)
        for field, w, g in zip(("sub", "task", "run"), want, got):
            if str(w) != str(g):
                _fail(motion_json, f"{field}-{g}", f"the name says {field}-{g}, but it holds {field}-{w} "
                                                   f"(BulletTherapy.SourcePath {rel.as_posix()!r}); a renamed file")
    _check_labels(motion_json, got, meta)


def _check_clock(t, fs, meta, mo_path, motion_json):
    """``SamplingFrequency`` agrees with the metadata's ``t_s``, and the clock's median step
    with both: a clock in ms (steps 1000 times too long) or a wrong rate is refused."""
    t_s = float(meta["t_s"])
    if abs(fs * t_s - 1.0) > CLOCK_TOLERANCE:
        _fail(motion_json, "SamplingFrequency", f"{fs:g} Hz, but BulletTherapy.Metadata.t_s is {t_s:g} s "
                                                f"({1 / t_s:g} Hz)")
    if len(t) < 2:
        return
    steps = np.diff(t)
    step = float(np.median(steps[np.isfinite(steps)])) if np.isfinite(steps).any() else float("nan")
    if not (abs(step * fs - 1.0) <= CLOCK_TOLERANCE):
        guess = " (a clock in ms?)" if abs(step * fs / 1000.0 - 1.0) <= CLOCK_TOLERANCE else ""
        _fail(mo_path, "column t", f"the clock steps by {step:g} (median), but SamplingFrequency "
                                   f"{fs:g} Hz in {motion_json.name} means {1 / fs:g} s{guess}")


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
    data = read_small_bytes(path_npy, _bids.MAX_BIDS_NPY_BYTES, "map (.npy)", BidsError)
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


def _read_session_bids(root: Path, motion_json: Path, progress=None):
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
    fs = float(fs)

    stem = motion_json.name[: -len("_motion.json")]
    m = re.fullmatch(rf"(sub-[A-Za-z0-9]+)_(task-[A-Za-z0-9]+)_tracksys-{TRACKSYS}_(run-\d+)", stem)
    if not m:
        _fail(motion_json, None, f"not a sub-<id>_task-<T>_tracksys-{TRACKSYS}_run-<k>_motion.json name")
    run_stem = f"{m.group(1)}_{m.group(2)}_{m.group(3)}"
    mdir = motion_json.parent
    _check_name(motion_json, m, rel, meta)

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
    _, table = _stream(mo_path, "motion recording", header=False, names=names,
                       hint=f" (one per channel of {ch_path.name})", progress=progress)
    col = {name: table[:, i] for i, name in enumerate(names)}
    n = len(table)
    _check_clock(col["t"], fs, meta, mo_path, motion_json)
    arrays = {"t": col["t"].copy()}
    for key, prefix in _STATES.items():
        group = [f"{prefix}_{ax}" for ax in _AXES]
        if any(g in col for g in group) and not all(g in col for g in group):
            _fail(ch_path, "name", f"{prefix}: give all of {', '.join(group)} or none")
        arrays[key] = np.column_stack([col[g] for g in group]) if group[0] in col else np.full((n, 3), np.nan)
    del col, table          # the columns are copied out: the table's memory can go

    # the button
    beh_path = root / m.group(1) / "beh" / f"{run_stem}_beh.tsv"
    bhead = _header(beh_path, "button table")
    if "t" not in bhead or "intensity" not in bhead:
        _fail(beh_path, "(header)", "needs the columns t and intensity")
    for c in bhead:
        if c != "t" and c not in _BEH:
            _fail(beh_path, "(header)", f"unknown column {c[:40]!r} (expected t, {', '.join(_BEH)})")
    _, btable = _stream(beh_path, "button table", header=True, progress=progress)
    if len(btable) != n:
        _fail(beh_path, "(rows)", f"{len(btable)} samples, but {mo_path.name} has {n}")
    bcol = {c: btable[:, i] for i, c in enumerate(bhead)}
    if not np.array_equal(bcol["t"], arrays["t"]):
        _fail(beh_path, "column t", f"differs from the clock of {mo_path.name}")
    del btable
    for k in _BEH:
        arrays[k] = bcol[k].copy() if k in bcol else np.full(n, np.nan)
    del bcol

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


def import_bids(directory, out, progress=None) -> list:
    """Rebuild the session files of the BIDS dataset ``directory`` (written by `export_bids`)
    under ``out``, each at its original relative path; returns the paths written.

    Every session is read and checked before the first is written; an existing file is never
    overwritten (SessionFileError, exit status 2). ``progress``: None, or a bar's maker
    ``progress(label, total, unit)`` (`commands.progress.ProgressBar`), shown while a TSV of
    `PROGRESS_BYTES` or more is read.
    """
    root, out = Path(directory), Path(out)
    if not root.is_dir():
        _fail(root, None, "no such folder (expected a BIDS dataset)")
    _read_json(root / "dataset_description.json", "dataset description")
    sidecars = sorted(root.glob(f"sub-*/motion/sub-*_tracksys-{TRACKSYS}_*_motion.json"))
    if not sidecars:
        _fail(root, None, f"no sub-*/motion/*_tracksys-{TRACKSYS}_*_motion.json: not a dataset written by "
                          "bullet-therapy export --bids")
    if len(sidecars) > _bids.MAX_BIDS_SESSIONS:
        _fail(root, None, f"{len(sidecars):,} sessions; a dataset holds at most {_bids.MAX_BIDS_SESSIONS:,}")
    sessions, seen = [], {}
    for sc in sidecars:
        rel, arrays, meta = _read_session_bids(root, sc, progress)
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
