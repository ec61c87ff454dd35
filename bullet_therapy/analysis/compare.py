"""A patient's progress: where discomfort rose or fell between two sessions (issue 15).

``bullet-therapy compare A.npz B.npz [--out DIR]``, or ``bullet-therapy compare DIR
[--participant ID --task LABEL] [--out DIR]`` for every session of one participant and task
in a folder (searched recursively), in time order.

The core is pure numpy (no I/O):

- `difference` ``B - A``, cell by cell (positive: more discomfort in B);
- `noise_level`: the spread of repeated trials of the same participant and task, per cell,
  pooled. A *repeat set* is the trials of one participant and task started on the same UTC
  day (one visit); the level is ``sqrt(sum over sets g, over the cells S_g where a map of
  the set exceeds the support threshold, of (x - set mean)^2 / sum over sets of |S_g| (n_g -
  1))``: the per-cell sample standard deviation (ddof = 1), pooled over cells and sets as a
  root mean square. With no set of >= 2 trials it is `DEFAULT_NOISE`, with its reason;
- `changes`: the cells where the map *rose* (``B - A > cut``) or *fell* (``B - A < -cut``),
  ``cut = k sqrt(2) noise`` with ``k = 2``: B - A of two maps each with per-cell spread
  ``noise`` has spread ``sqrt(2) noise``, and a change must exceed two of those; the
  discomfort area of each map (cells above
  the support threshold 0.01, DESIGN.md section 5) as a count, a fraction of the grid and a
  volume in deg^3 (count x the cell's volume); the peak of each and their change.

The shell (`compare_files`; the command: `bullet_therapy.commands.compare`) reads the
sessions, refuses maps on different grids and sessions of different participants or tasks (one
line naming the file: exit 2), including
those that share the labels but not the person, the task or the arm (a participant against a
simulated patient, two patients, two task definitions by ``task_sha256``, left against right;
a folder's sessions of one participant and task are held to the same), orders a
folder's sessions by ``metadata.started_at`` then run, and compares each with the next.
The summary line and the figure are of the FIRST against the LAST (the progress over the
whole folder); ``compare.csv`` / ``compare.json`` hold every consecutive pair and that one.
Files go to ``--out`` (default: a folder ``compare_<B's stem>`` beside B, so that nothing but
trials sits beside the trials): ``compare.png`` / ``.pdf`` (A, B, and the difference, the
signed value of largest size over AR, with the rose and fell cells outlined), ``compare.json``
and ``compare.csv``.

>>> a = np.zeros((1, 3, 1)); b = a.copy(); b[0, 1, 0] = 0.5
>>> c = changes(a, b, 0.1)          # cut: 2 sqrt(2) 0.1 = 0.28
>>> int(c.rose.sum()), int(c.fell.sum()), c.peak_change
(1, 0, 0.5)
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..compensation import is_derived
from ..errors import BadInput
from ..metrics import SUPPORT_THRESHOLD
from .figures import write_compare_figure
from .output import fmt, write_bytes
from .sessions import trial_label

__all__ = ["DEFAULT_NOISE", "DEFAULT_NOISE_REASON", "difference", "noise_level", "changes",
           "Changes", "CompareResult", "sessions_of", "last_two", "compare_files"]

#: Stated noise level when no repeats are at hand. Measured on the real program: 5 headless
#: trials (``trial --headless --task T --seed 1..5 --audio none``, the simulated participant)
#: of each of tasks A, B and C, one repeat set per task, gave a pooled per-cell standard
#: deviation (`noise_level`) of 0.030 / 0.025 / 0.027; 0.03 is the largest, rounded.
DEFAULT_NOISE = 0.03
DEFAULT_NOISE_REASON = ("default 0.03: the pooled per-cell spread of 5 simulated repeats of "
                        "each of tasks A, B, C was 0.025-0.030")
#: A change is beyond the noise when |B - A| > K_SPREAD * sqrt(2) * noise.
K_SPREAD = 2.0


def _grid_check(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"maps on different grids: {a.shape} and {b.shape}")
    return a, b


def difference(a_map, b_map):
    """``b_map - a_map`` cell by cell: positive where B (the later) has more discomfort."""
    a, b = _grid_check(a_map, b_map)
    return b - a


def noise_level(maps, groups=None, threshold=SUPPORT_THRESHOLD, default=DEFAULT_NOISE):
    """``(level, reason)``: the pooled per-cell spread of repeated maps (module docstring).

    ``maps``: a sequence of maps on one grid; ``groups``: a label per map (the repeat set it
    belongs to: trials of one visit), all one set when None. Sets of one map tell nothing and
    are left out; with no set of >= 2 maps, or no cell above ``threshold``, ``(default,
    reason)``.
    """
    maps = [np.asarray(m, dtype=float) for m in maps]
    groups = [0] * len(maps) if groups is None else list(groups)
    if len(groups) != len(maps):
        raise ValueError(f"{len(maps)} maps but {len(groups)} group labels")
    sets = {}
    for g, m in zip(groups, maps):
        sets.setdefault(g, []).append(m)
    sets = [np.stack(v) for v in sets.values() if len(v) >= 2]
    if not sets:
        why = DEFAULT_NOISE_REASON if default == DEFAULT_NOISE else f"default {default:g}"
        return float(default), f"no repeats ({why})"
    shapes = {s.shape[1:] for s in sets}
    if len(shapes) > 1:
        raise ValueError(f"maps on different grids: {sorted(shapes)}")
    ss, dof, n_cells = 0.0, 0, 0
    for s in sets:
        support = np.any(s > threshold, axis=0)
        x = s[:, support]
        ss += float(((x - x.mean(axis=0)) ** 2).sum())
        dof += int(support.sum()) * (len(s) - 1)
        n_cells += int(support.sum())
    if dof == 0:
        return float(default), "repeats have no cell above the support threshold (default)"
    n_maps = sum(len(s) for s in sets)
    level = math.sqrt(ss / dof)
    return level, (f"pooled per-cell sd of {n_maps} repeats in {len(sets)} set(s), "
                   f"over {n_cells} cells")


@dataclass
class Changes:
    """What changed from map A to map B (`changes`)."""

    diff: np.ndarray = field(repr=False)
    rose: np.ndarray = field(repr=False)
    fell: np.ndarray = field(repr=False)
    noise: float
    cut: float
    threshold: float
    peak_a: float
    peak_b: float
    peak_change: float
    area_a_cells: int
    area_b_cells: int
    n_cells: int
    cell_deg3: float

    @property
    def n_rose(self):
        return int(self.rose.sum())

    @property
    def n_fell(self):
        return int(self.fell.sum())

    @property
    def area_change_cells(self):
        return self.area_b_cells - self.area_a_cells

    @property
    def area_change_pct(self):
        """Relative change of the area, %; NaN when A has none."""
        if self.area_a_cells == 0:
            return float("nan")
        return 100.0 * (self.area_b_cells - self.area_a_cells) / self.area_a_cells

    def as_dict(self):
        return {"noise": self.noise, "cut": self.cut, "threshold": self.threshold, "peak_a": self.peak_a,
                "peak_b": self.peak_b, "peak_change": self.peak_change,
                "area_a_cells": self.area_a_cells, "area_b_cells": self.area_b_cells,
                "area_a_fraction": self.area_a_cells / self.n_cells,
                "area_b_fraction": self.area_b_cells / self.n_cells,
                "area_a_deg3": self.area_a_cells * self.cell_deg3,
                "area_b_deg3": self.area_b_cells * self.cell_deg3,
                "area_change_cells": self.area_change_cells,
                "area_change_pct": self.area_change_pct,
                "n_rose": self.n_rose, "n_fell": self.n_fell, "n_cells": self.n_cells,
                "cell_deg3": self.cell_deg3}


def changes(a, b, noise, threshold=SUPPORT_THRESHOLD, cell_deg3=1.0, k=K_SPREAD):
    """Where B rose or fell from A beyond the noise (``B - A > cut`` / ``< -cut``, ``cut = k
    sqrt(2) noise``; ``k = 1 / sqrt(2)`` makes the cut ``noise`` itself), the
    discomfort area of each (cells above ``threshold``; ``cell_deg3`` converts a count to a
    volume: 64 deg^3 on the 4 deg grid) and the peak of each. NaN cells count as 0."""
    a, b = _grid_check(a, b)
    a = np.nan_to_num(a, nan=0.0)
    b = np.nan_to_num(b, nan=0.0)
    d = b - a
    noise = float(noise)
    if not (noise >= 0 and math.isfinite(noise)):
        raise ValueError(f"noise: expected a level >= 0, got {noise!r}")
    pa = float(a.max()) if a.size else 0.0
    pb = float(b.max()) if b.size else 0.0
    cut = float(k) * math.sqrt(2.0) * noise
    return Changes(diff=d, rose=d > cut, fell=d < -cut, noise=noise, cut=cut, threshold=float(threshold),
                   peak_a=pa, peak_b=pb, peak_change=pb - pa,
                   area_a_cells=int((a > threshold).sum()), area_b_cells=int((b > threshold).sum()),
                   n_cells=int(a.size), cell_deg3=float(cell_deg3))


# --------------------------------------------------------------------------- the shell

def _day(s):
    return str(s.metadata.get("started_at", ""))[:10]


def _order_key(s):
    return (str(s.metadata.get("started_at", "")), int(s.metadata.get("run", 0)), str(s.path))


def _cell_deg3(s):
    vol = 1.0
    for k in ("ar_deg", "pe_deg", "se_deg"):
        ax = s.arrays[k]
        vol *= float(np.median(np.diff(ax))) if ax.size > 1 else 1.0
    return vol


def _same_study(sessions):
    """Refuse sessions on other grids, of other participants or tasks, naming the file."""
    first = sessions[0]
    for s in sessions[1:]:
        for k in ("ar_deg", "pe_deg", "se_deg"):
            if s.arrays[k].shape != first.arrays[k].shape or not np.allclose(s.arrays[k], first.arrays[k]):
                raise BadInput(f"{s.path}: {k}: the map is on another grid than {first.path.name}'s "
                               f"({s.arrays[k].size} vs {first.arrays[k].size} cells on this axis, "
                               f"{s.arrays[k][0]:g}..{s.arrays[k][-1]:g} vs "
                               f"{first.arrays[k][0]:g}..{first.arrays[k][-1]:g} deg)")
        for k in ("participant", "task"):
            if str(s.metadata[k]) != str(first.metadata[k]):
                raise BadInput(f"{s.path}: metadata.{k}: {s.metadata[k]!r}, but {first.path.name} is "
                               f"{first.metadata[k]!r}; compare sessions of one participant and task")
        _same_person_and_task(first, s)


def _who(meta):
    """Who pressed the button: ``("patient", name)`` for a simulated patient, else
    ``("participant", None)`` (a person, or the simulated participant)."""
    pat = meta.get("patient")
    if isinstance(pat, dict):
        return "patient", str(pat.get("name"))
    return "participant", None


def _same_person_and_task(first, s):
    """Refuse what shares the labels but not the person, the task or the arm: a participant
    against a simulated patient (both may be sub-01), two patients, two task definitions under
    one label (``task_sha256``), or the other side. A file without ``task_sha256`` (schema /1)
    cannot tell, and is let through on its label."""
    a, b = first.metadata, s.metadata
    wa, wb = _who(a), _who(b)
    if wa[0] != wb[0]:
        def say(w):
            return f"a simulated patient ({w[1]})" if w[0] == "patient" else "a participant (no patient)"
        raise BadInput(f"{s.path}: metadata.patient: {say(wb)}, but {first.path.name} is {say(wa)}; "
                       f"a participant's map and a patient's are not one person's progress")
    if wa != wb:
        raise BadInput(f"{s.path}: metadata.patient.name: {wb[1]!r}, but {first.path.name} is patient "
                       f"{wa[1]!r}; compare one patient's sessions")
    ha, hb = a.get("task_sha256"), b.get("task_sha256")
    if ha and hb and ha != hb:
        raise BadInput(f"{s.path}: metadata.task_sha256: task {b['task']!r} is defined otherwise than in "
                       f"{first.path.name} ({hb[:12]}... vs {ha[:12]}...); compare sessions of one task "
                       f"definition")
    if a.get("side") != b.get("side"):
        raise BadInput(f"{s.path}: metadata.side: {b.get('side')!r}, but {first.path.name} is "
                       f"{a.get('side')!r}; compare sessions of one arm")


def _folder_sessions(folder, participant=None, task=None, notes=None):
    """Sessions under ``folder`` of one participant and task (trials only, not derived
    copies); files that are not sessions are named in one line each of ``notes`` (a list)
    and left out."""
    from ..storage.session_file import SessionFileError, read_session

    found = []
    for p in sorted(Path(folder).rglob("*.npz")):
        if p.name.startswith(".") or not p.is_file():
            continue
        try:
            s = read_session(p)
        except SessionFileError as e:
            if notes is not None:
                notes.append(f"bullet-therapy compare: skipped {e}")
            continue
        if is_derived(s.metadata):
            continue
        if participant is not None and str(s.metadata["participant"]).lower() != str(participant).lower():
            continue
        if task is not None and str(s.metadata["task"]).lower() != str(task).lower():
            continue
        found.append(s)
    groups = sorted({(str(s.metadata["participant"]), str(s.metadata["task"])) for s in found})
    if len(groups) > 1:
        names = ", ".join(f"sub-{p} task-{t}" for p, t in groups[:6]) + (" ..." if len(groups) > 6 else "")
        raise BadInput(f"{folder}: sessions of {len(groups)} participant/task pairs ({names}): "
                       f"choose one with --participant ID --task LABEL")
    if len(found) < 2:
        which = " ".join(x for x in (participant and f"participant {participant}",
                                     task and f"task {task}") if x)
        raise BadInput(f"{folder}: {len(found)} valid session file(s){' of ' + which if which else ''}; "
                       f"a comparison needs at least 2")
    return sorted(found, key=_order_key)


def sessions_of(folder, participant, task):
    """Paths of the session files named ``sub-<participant>_task-<task>_run-*.npz`` under
    ``folder`` (and its ``sub-<participant>/``), by name alone: cheap enough for a GUI to ask
    often. Labels are sanitised as file names are."""
    from ..naming import sanitize_label
    from ..storage.session_file import parse_session_name

    try:
        sub, lab = sanitize_label(participant), sanitize_label(task)
    except ValueError:
        return []
    folder = Path(folder)
    out = []
    for d in (folder, folder / f"sub-{sub}"):
        if not d.is_dir():
            continue
        for p in d.glob("*.npz"):
            parsed = parse_session_name(p.name)
            if (parsed and parsed[0].lower() == sub.lower() and parsed[1].lower() == lab.lower()
                    and p.suffix == ".npz" and p.name.count(".") == 1):
                out.append(p)
    return sorted(out)


def last_two(folder, participant, task):
    """The two latest sessions (by ``started_at``, then run) of a participant and task in
    ``folder``; BadInput when there are fewer than two."""
    from ..storage.session_file import SessionFileError, read_session

    sessions = []
    for p in sessions_of(folder, participant, task):
        try:
            s = read_session(p)
        except SessionFileError:
            continue
        if not is_derived(s.metadata):
            sessions.append(s)
    if len(sessions) < 2:
        raise BadInput(f"{folder}: {len(sessions)} saved session(s) of sub-{participant} task-{task}; "
                       f"a comparison needs an earlier one")
    return [s.path for s in sorted(sessions, key=_order_key)[-2:]]


@dataclass
class CompareResult:
    """What `compare_files` did: the sessions in order, the pairs compared, the files written."""

    sessions: list
    noise: float
    noise_reason: str
    pairs: list                  # (i, j, Changes): consecutive pairs, then first -> last
    overall: Changes
    out: Path
    files: list
    line: str
    notes: list = field(default_factory=list)    # one line each: files left out (stderr)


def _fmt_signed(x, digits=2):
    return "n/a" if not math.isfinite(x) else f"{x:+.{digits}f}"


def _summary(a, b, c, reason_short):
    if c.area_a_cells:
        area = f"area {c.area_change_pct:+.0f} %"
    else:
        area = f"area {c.area_change_cells:+d} cells (none before)"
    return (f"{trial_label(a)} -> run-{b.metadata['run']}: peak {_fmt_signed(c.peak_change)}, {area} "
            f"(rose in {c.n_rose} cells, fell in {c.n_fell}, noise {c.noise:.2f}{reason_short})")


def compare_files(paths_or_folder, out=None, participant=None, task=None, notes=None):
    """Read, check, compare and write (module docstring); returns a `CompareResult`.

    ``paths_or_folder``: two or more session files (compared in the order given), or one
    folder (its sessions of one participant and task, ``participant`` / ``task`` choose, in
    time order). Raises BadInput (one line naming the file) for anything it cannot compare.
    A folder's files that are not sessions are named, one line each, in ``notes`` (a list the
    caller gives, so that it has them even when a refusal is raised; also
    ``CompareResult.notes``).
    """
    from ..storage.session_file import read_session

    notes = [] if notes is None else notes
    items = [paths_or_folder] if isinstance(paths_or_folder, (str, Path)) else list(paths_or_folder)
    if len(items) == 1 and Path(items[0]).is_dir():
        sessions = _folder_sessions(items[0], participant, task, notes)
        folder_mode = True
    else:
        if len(items) < 2:
            raise BadInput(f"{items[0] if items else 'compare'}: give two session files A.npz B.npz, "
                           f"or one folder")
        for p in items:
            p = Path(p)
            if p.is_dir():
                raise BadInput(f"{p}: a folder; give either one folder or session files")
            if p.exists() and not p.is_file():     # a FIFO or a device: open() would block
                raise BadInput(f"{p}: not a regular file (a FIFO, socket or device), not a session file")
        sessions = [read_session(p) for p in items]
        folder_mode = False
    _same_study(sessions)
    maps = [np.nan_to_num(s.arrays["map"], nan=0.0) for s in sessions]
    thr = float(sessions[-1].metadata.get("support_threshold", SUPPORT_THRESHOLD) or SUPPORT_THRESHOLD)
    if folder_mode:
        noise, reason = noise_level(maps, [_day(s) for s in sessions], thr)
    else:
        noise, reason = DEFAULT_NOISE, f"session files given: no repeats to measure ({DEFAULT_NOISE_REASON})"
    vol = _cell_deg3(sessions[0])
    pairs = [(i, i + 1, changes(maps[i], maps[i + 1], noise, thr, vol)) for i in range(len(maps) - 1)]
    overall = pairs[0][2] if len(maps) == 2 else changes(maps[0], maps[-1], noise, thr, vol)
    if len(maps) > 2:
        pairs.append((0, len(maps) - 1, overall))
    b_path = sessions[-1].path
    out = Path(out) if out is not None else b_path.parent / f"compare_{b_path.stem}"
    a, b = sessions[0], sessions[-1]
    short = "" if reason.startswith("pooled") else ", default"
    files = _write_outputs(out, sessions, pairs, overall, noise, reason)
    line = _summary(a, b, overall, short) + f"; {files[0]}"
    return CompareResult(sessions, noise, reason, pairs, overall, out, files, line, notes)


CSV_COLUMNS = ("a", "b", "participant", "task", "run_a", "run_b", "started_a", "started_b", "noise",
               "cut", "threshold", "peak_a", "peak_b", "peak_change", "area_a_cells", "area_b_cells",
               "area_a_fraction", "area_b_fraction", "area_a_deg3", "area_b_deg3",
               "area_change_cells", "area_change_pct", "n_rose", "n_fell", "n_cells", "cell_deg3")


def _pair_row(sessions, i, j, c):
    a, b = sessions[i], sessions[j]
    return {"a": str(a.path), "b": str(b.path), "participant": a.metadata["participant"],
            "task": a.metadata["task"], "run_a": a.metadata["run"], "run_b": b.metadata["run"],
            "started_a": a.metadata.get("started_at"), "started_b": b.metadata.get("started_at"),
            **c.as_dict()}


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_outputs(out, sessions, pairs, overall, noise, reason):
    out.mkdir(parents=True, exist_ok=True)
    rows = [_pair_row(sessions, i, j, c) for i, j, c in pairs]
    files = write_compare_figure(sessions[0], sessions[-1], overall, out)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow([fmt(r[k]) for k in CSV_COLUMNS])
    files.append(write_bytes(out / "compare.csv", buf.getvalue().encode("utf-8")) or out / "compare.csv")
    doc = {"sessions": [str(s.path) for s in sessions],
           "order": "metadata.started_at, then run (a folder); as given (files)",
           "noise": noise, "noise_reason": reason,
           "rule": "rose: B - A > cut; fell: B - A < -cut; cut = 2 sqrt(2) noise; area: cells above the threshold",
           "pairs": [{k: _json_safe(v) for k, v in r.items()} for r in rows],
           "overall": {"a": str(sessions[0].path), "b": str(sessions[-1].path),
                       **{k: _json_safe(v) for k, v in overall.as_dict().items()}}}
    files.append(write_bytes(out / "compare.json", json.dumps(doc, indent=1).encode("utf-8"))
                 or out / "compare.json")
    return [Path(f) for f in files]
