"""Reading a study folder for the analysis: its session files, their content (two files of one
trial are one trial), the participants' familiarisation readings, and Table I's rows (one per
task label and task definition)."""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np

from ..metrics import map_score_layer

__all__ = ["find_sessions", "content_key", "stored_layer_score", "task_rows", "row_key"]

TASK_ORDER = ("A", "B", "C")


def find_sessions(root, exclude=()):
    """Every ``*.npz`` under ``root`` (recursively, sorted), outside the ``exclude`` folders."""
    root = Path(root)
    ex = [Path(e).resolve() for e in exclude]
    out = []
    for p in sorted(root.rglob("*.npz")):
        if p.name.startswith("."):
            continue
        rp = p.resolve()
        if any(rp == e or e in rp.parents for e in ex):
            continue
        if p.is_file():
            out.append(p)
    return out



def content_key(session):
    """A session's content: sha256 over its arrays (sorted keys; dtype, shape and bytes of
    each) and its metadata (JSON, sorted keys). Two files with the same key hold the same
    trial, whatever their names or their zip archives' timestamps."""
    h = hashlib.sha256()
    for key in sorted(session.arrays):
        a = np.asarray(session.arrays[key])
        h.update(f"{key}\0{a.dtype.str}\0{a.shape}\0".encode("utf-8"))
        h.update(a.tobytes())
    h.update(json.dumps(session.metadata, sort_keys=True).encode("utf-8"))
    return h.hexdigest()


def stored_layer_score(session):
    """The file's own ``map_score_layer``; a /1 file has none (NaN), so it is computed from
    the file's maps the way a /2 file stores it."""
    v = float(session.arrays["map_score_layer"])
    if math.isfinite(v) or not has_reference(session):
        return v
    return map_score_layer(session.map, session.reference_map, session.ar_deg,
                           float(session.metadata.get("support_threshold", 0.01)))


def has_reference(s):
    return bool(np.any(s.reference_map > 0)) and bool(np.any(np.isfinite(s.reference_intensity)))


def fam_info(sessions):
    """participant -> (delay_s, gain) from their (first) familiarisation file."""
    info = {}
    for s in sorted(sessions, key=lambda s: (str(s.metadata.get("participant")), s.metadata.get("run", 0))):
        fam = s.metadata.get("familiarisation")
        pid = str(s.metadata.get("participant"))
        if isinstance(fam, dict) and pid not in info:
            d, g = fam.get("delay_s"), fam.get("gain")
            info[pid] = (float(d) if isinstance(d, (int, float)) else float("nan"),
                         float(g) if isinstance(g, (int, float)) else float("nan"))
    return info



def task_key(label):
    return (TASK_ORDER.index(label) if label in TASK_ORDER else len(TASK_ORDER), label)


#: A row name's suffix when one task label holds several task definitions (see `task_rows`).
_ROW_SUFFIX = re.compile(r"(.*)@([0-9a-f]{8,64}|nohash)", re.DOTALL)


def row_key(name):
    """The order of Table I's rows: `task_key` of the row name's label part, then its
    ``@<hash>`` suffix (the plain label, the most common definition, first)."""
    m = _ROW_SUFFIX.fullmatch(name)
    label, suffix = (m.group(1), m.group(2)) if m else (name, "")
    return (*task_key(label), suffix)


def task_rows(sessions, identity=None):
    """Table I's rows of reference trials: ``{row name: [sessions]}``.

    Trials are grouped by task label AND task definition (``task_sha256``, or ``identity(s)``:
    `table_trials.TaskFinder.identity` finds it for a /1 file from its reference map; None
    counts as a definition of its own): a custom task that happens to be called "A" is
    not averaged into task A. The most common definition of a label (ties: the first file's)
    keeps the plain label; any other is ``<label>@<first 8 hex digits>`` (more digits if two
    share 8), ``<label>@nohash`` for the files without one. Also returns ``[(label, [row
    names])]`` for each label split into several rows."""
    by_label = {}
    for s in sessions:
        label = str(s.metadata.get("task"))
        sha = s.metadata.get("task_sha256") if identity is None else identity(s)
        by_label.setdefault(label, {}).setdefault(sha if isinstance(sha, str) else None, []).append(s)
    rows, splits = {}, []
    for label, defs in by_label.items():
        ranked = sorted(defs, key=lambda sha: -len(defs[sha]))    # stable: ties keep file order
        hashes = [sha for sha in ranked[1:] if sha is not None]
        n = 8
        while len({sha[:n] for sha in hashes}) < len(hashes):
            n += 1
        names = {}
        for i, sha in enumerate(ranked):
            names[sha] = label if i == 0 else f"{label}@{'nohash' if sha is None else sha[:n]}"
        for sha in ranked:
            rows[names[sha]] = defs[sha]
        if len(ranked) > 1:
            splits.append((label, sorted(names.values(), key=row_key)))
    return {name: rows[name] for name in sorted(rows, key=row_key)}, sorted(splits, key=lambda x: task_key(x[0]))




def shown_path(path, directory):
    """``path`` as the study names it: relative to ``directory`` when inside it."""
    try:
        return Path(path).relative_to(directory).as_posix()
    except ValueError:
        return str(path)


def relative_name(s, directory):
    try:
        return s.path.resolve().relative_to(Path(directory).resolve()).as_posix()
    except ValueError:
        return s.path.name


def trial_label(s):
    """``sub-<id> task-<label> run-<n>``: a session as the figures and `compare` name it."""
    return f"sub-{s.metadata['participant']} task-{s.metadata['task']} run-{s.metadata['run']}"
