"""The study's analysis: Table I, Figs. 4, 6 and 7, response delays, delay-compensated maps.

``bullet-therapy analyze DIR --out REPORT`` reads every session file under ``DIR`` (searched
recursively, so a study's ``sub-*/`` folders are found; files that are not ``.npz`` are
ignored, a broken ``.npz`` is named in one line on stderr and skipped, and so is a duplicate:
a symbolic link to a file already read, or a copy with the same arrays and metadata) and
writes, under ``REPORT``:

- ``table1.csv``, ``table1.md``: per task (label and definition, ``task_sha256``: a label
  with several definitions gives several rows, ``A``, ``A@1a2b3c4d``, `_task_rows`), the
  mean and sample standard deviation (ddof = 1, `metrics.mean_std`) of the trials' *stored*
  intensity and map scores (paper Table I), the
  mean response delay, the same statistics for the delay-compensated copies, then (DESIGN.md
  section 5) the map score's layer reading, both scores' floor and ceiling on the trials' own
  paths (`metrics.baselines`: nothing pressed, a perfect participant) and the along-path
  location of the drawn discomfort, raw and compensated (`metrics.location_shifts`); extra
  columns after those: the compensated scores with the participant's familiarisation gain
  also divided out (see below), and crossing counts; last, ``n_incomplete``: the row's trials
  cut short, kept out of its ``n_trials`` and means (`bullet_therapy.analysis.table_trials`);
- ``delays.csv``: one row per trial: its response delay (`metrics.response_delay`), the
  participant's familiarisation delay and gain, the raw and compensated scores and locations;
- ``fig6.png``/``.pdf``: the average drawn map per task (maximum over AR: AR is locked at 0
  and 0 is not a 4-deg grid node) above its reference map, with the path and its numbered
  phases; ``fig7.png``/``.pdf``: mean and spread (one standard deviation) of the input and
  the reference intensity over normalised trial time;
- ``compensated/<same relative path>.npz``: each reference trial again as a FULL session
  file whose map and scores are rebuilt from the intensity at ``t + delay`` (DESIGN.md
  section 3, ``delay_compensation_s`` in its metadata): the paper's Discussion asks that the
  delay "be effectively identified and eliminated in our maps"; ``gain_compensated/``: the
  same with the intensity also divided by the participant's familiarisation gain
  (``gain_compensation`` in its metadata);
- ``fig4/<stem>.png``/``.pdf`` on request: a Fig. 4-style figure of a trial (map snapshots
  over time, the input i(t), PE and SE over time);
- ``report.md``: the table, what compensation and gain correction did, what was skipped;
- simulated patients' trials (metadata ``patient``) never enter Table I's rows: they are
  reported apart (`analyze_recovery`, DESIGN.md section 5) in ``recovery.md``,
  ``recovery.csv`` (per raw trial), ``recovery_tasks.csv`` and a section of ``report.md``: per
  task the waterfall raw, + delay, + gain (the patient's familiarisation delay and gain), +
  GH calibration (the calibrated twin: same patient and seed, ``--calibrate-shoulder``), all
  together, the floor, and the share of the gap each closes (`bullet_therapy.recovery`: a
  corrected error below the floor is over-correction), every error over the RAW trial's
  region; corrected copies under ``recovery/<step>/`` and ``recovery.png``/``.pdf``.

The delay removed is, by default, each participant's familiarisation delay (``--delay-source
fam``): compensation is then judged with a delay measured on another trial, never fitted on
the very trial being judged; a participant without a familiarisation file is not compensated.
``--delay-source response`` uses each trial's own `metrics.response_delay` instead (the
fitted-in-sample case, for comparison).

Gain correction: the familiarisation trial measures how much a participant presses for a
heard level (``gain``, `metrics.familiarisation_summary`); dividing the shifted input by it
(clipped to 1) removes the systematic underestimation too (``gain_compensation``, DESIGN.md
section 3).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import EXIT_OK, EXIT_USAGE, UsageError
from ..storage.atomic import write_atomic
from ..compensation import compensated_intensity, drawn_intensity, gain_compensation, rebuild_map
from ..discomfort_map import DiscomfortMap
from ..metrics import (baselines, intensity_score, location_shifts, map_score, map_score_layer,
                      mean_std, recovery_error, recovery_region, response_delay)
from ..commands.progress import ProgressBar
from ..recovery import STEP_TITLES, STEPS, TARGET_SHARE, pair_twins, twin_key, waterfall
from ..storage.session_file import SessionFileError, read_session, write_session
from .table_trials import TABLE1_COMPLETENESS, TaskFinder, incomplete_md, split_incomplete

__all__ = ["TABLE1_COLUMNS", "TrialResult", "Report", "compensated_intensity", "rebuild_map",
           "compensate", "find_sessions", "analyze", "run_analyze", "write_fig4",
           "phase_waypoints", "analyze_recovery", "write_recovery_figure", "RECOVERY_COLUMNS"]

TABLE1_COLUMNS = ("task", "n_trials", "intensity_score_mean", "intensity_score_std",
                  "map_score_mean", "map_score_std", "delay_s_mean",
                  "map_score_compensated_mean", "map_score_compensated_std")
#: DESIGN.md section 5's columns, in its order, after the required ones.
TABLE1_READINGS = ("map_score_layer_mean", "map_score_layer_std", "intensity_score_nothing",
                   "intensity_score_perfect", "map_score_nothing", "map_score_perfect",
                   "map_score_layer_nothing", "map_score_layer_perfect",
                   "location_error_deg_mean", "location_error_compensated_deg_mean",
                   "centroid_shift_deg_mean", "centroid_shift_compensated_deg_mean",
                   "abs_centroid_shift_deg_mean", "abs_centroid_shift_compensated_deg_mean")
#: Columns after those (beyond DESIGN.md): compensation with the gain divided out too, and
#: how many reference crossings were measured or missed.
TABLE1_EXTRA = ("intensity_score_compensated_mean", "map_score_layer_compensated_mean",
                "intensity_score_gain_corrected_mean", "map_score_gain_corrected_mean",
                "map_score_gain_corrected_std", "map_score_layer_gain_corrected_mean",
                "n_crossings", "n_missed", "n_missed_compensated", "n_not_compensated")
DELAY_COLUMNS = ("file", "participant", "task", "run", "n_samples", "duration_s",
                 "intensity_score", "map_score", "map_score_layer", "delay_s", "fam_delay_s",
                 "fam_gain", "delay_compensation_s", "intensity_score_compensated",
                 "map_score_compensated", "map_score_layer_compensated",
                 "intensity_score_gain_corrected", "map_score_gain_corrected",
                 "map_score_layer_gain_corrected",
                 "location_error_deg", "location_error_compensated_deg", "centroid_shift_deg",
                 "centroid_shift_compensated_deg", "abs_centroid_shift_deg",
                 "abs_centroid_shift_compensated_deg", "n_crossings", "n_missed",
                 "n_missed_compensated", "intensity_score_nothing", "map_score_nothing",
                 "map_score_perfect", "map_score_layer_nothing", "map_score_layer_perfect",
                 "compensated_file")
DELAY_SOURCES = ("fam", "response")
_TASK_ORDER = ("A", "B", "C")


# --------------------------------------------------------------------------- the core

def compensate(session, delay_s, source="response_delay", gain=1.0, memo=None):
    """A full session (``arrays, metadata``) of ``session`` with its delay (and, with ``gain``,
    its gain) removed.

    The logged samples are kept as they are; ``delay_compensation_s`` and
    ``gain_compensation`` are set, and the map and every score are rebuilt from the intensity
    at ``t + delay``, divided by ``gain`` (`drawn_intensity`). ``memo``: a `MapMemo` shared
    by one analysis, so that a map already drawn from the same samples is not drawn again.
    """
    arrays = {k: np.array(v, copy=True) for k, v in session.arrays.items()}
    metadata = json.loads(json.dumps(session.metadata))
    metadata["delay_compensation_s"] = float(delay_s)
    metadata["gain_compensation"] = float(gain)
    metadata["compensation"] = {"source": source, "of": str(session.path),
                                "delay_s": float(delay_s), "gain": float(gain)}
    drawn = drawn_intensity(arrays, metadata)
    arrays["map"] = (memo or _NO_MEMO)(rebuild_map, arrays, metadata, drawn)
    threshold = float(metadata.get("support_threshold", 0.01))
    arrays["intensity_score"] = np.float64(intensity_score(arrays["reference_intensity"], drawn))
    arrays["map_score"] = np.float64(map_score(arrays["map"], arrays["reference_map"], threshold))
    arrays["map_score_layer"] = np.float64(map_score_layer(arrays["map"], arrays["reference_map"],
                                                           arrays["ar_deg"], threshold))
    return arrays, metadata


def is_derived(metadata):
    """A copy made by an analysis (delay- or gain-compensated, or a patient's corrected
    copy), not a trial."""
    return (float(metadata.get("delay_compensation_s", 0.0) or 0.0) != 0.0
            or gain_compensation(metadata) != 1.0 or metadata.get("recovery_correction") is not None)


class MapMemo:
    """Results of the map-drawing functions (`rebuild_map`, `metrics.baselines`,
    `metrics.recovery_region`) within one `analyze` run, keyed by the content of their
    arguments, so that each distinct map is drawn once: trials along the same path (every
    simulated trial of a task) share their perfect participant's map, and a gain of exactly 1
    makes the gain-corrected copy the delay-compensated one again.

    Results without arrays (a trial's floor and ceiling scores) are kept for the whole run;
    maps only for the last ``keep`` calls (what repeats within a trial), because a study's
    worth of maps would double the memory the sessions already take. Shared results are
    made read-only."""

    def __init__(self, enabled=True, keep=4):
        self.enabled = enabled
        self.keep = keep
        self._numbers = {}
        self._maps = OrderedDict()

    def __call__(self, fn, *args):
        if not self.enabled:
            return fn(*args)
        if fn is rebuild_map:
            # only these parts of a session reach the map (compensation.rebuild_map)
            arrays, metadata, intensity = args
            parts = (arrays["alpha_hat_deg"], arrays["ar_deg"], metadata.get("resolution_deg"),
                     metadata.get("widths_deg"), intensity)
        else:
            parts = args
        key = (fn.__module__, fn.__qualname__, _content_digest(parts))
        if key in self._numbers:
            return self._numbers[key]
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        result = _read_only(fn(*args))
        if _arrays_in(result):
            self._maps[key] = result
            while len(self._maps) > self.keep:
                self._maps.popitem(last=False)
        else:
            self._numbers[key] = result
        return result


_NO_MEMO = MapMemo(enabled=False)


def _content_digest(parts):
    h = hashlib.sha256()
    for x in parts:
        if isinstance(x, np.ndarray):
            h.update(f"a{x.dtype.str}{x.shape}\0".encode("utf-8"))
            h.update(np.ascontiguousarray(x).tobytes())
        else:
            h.update(f"{type(x).__name__}:{x!r}\0".encode("utf-8"))
    return h.hexdigest()


def _arrays_in(result):
    return [x for x in (result if isinstance(result, tuple) else (result,)) if isinstance(x, np.ndarray)]


def _read_only(result):
    for x in _arrays_in(result):
        x.setflags(write=False)
    return result


def stored_layer_score(session):
    """The file's own ``map_score_layer``; a /1 file has none (NaN), so it is computed from
    the file's maps the way a /2 file stores it."""
    v = float(session.arrays["map_score_layer"])
    if math.isfinite(v) or not _has_reference(session):
        return v
    return map_score_layer(session.map, session.reference_map, session.ar_deg,
                           float(session.metadata.get("support_threshold", 0.01)))


def _has_reference(s):
    return bool(np.any(s.reference_map > 0)) and bool(np.any(np.isfinite(s.reference_intensity)))


def phase_waypoints(alpha_ref_deg, t_s=0.01, still_fraction=0.05):
    """The turning points of a logged reference path (the robot stops at each waypoint:
    trapezoidal profile): start, every stop, end; rows [AR, PE, SE]."""
    a = np.asarray(alpha_ref_deg, dtype=float)
    a = a[np.all(np.isfinite(a), axis=1)]
    if len(a) < 3:
        return a
    speed = np.linalg.norm(np.diff(a, axis=0), axis=1) / t_s
    if not np.any(speed > 0):
        return a[:1]
    still = speed < still_fraction * speed.max()
    points = [a[0]]
    k = 0
    while k < len(still):
        if still[k]:
            j = k
            while j < len(still) and still[j]:
                j += 1
            mid = a[(k + j) // 2 + 1]
            if np.linalg.norm(mid - points[-1]) > 1.0:
                points.append(mid)
            k = j
        else:
            k += 1
    if np.linalg.norm(a[-1] - points[-1]) > 1.0:
        points.append(a[-1])
    return np.array(points)


# --------------------------------------------------------------------------- reading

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


@dataclass
class TrialResult:
    """What the analysis found for one reference trial (the columns of ``delays.csv``)."""

    path: Path
    rel: str
    participant: str
    task: str
    run: int
    n_samples: int
    duration_s: float
    intensity_score: float
    map_score: float
    map_score_layer: float
    delay_s: float
    fam_delay_s: float = float("nan")
    fam_gain: float = float("nan")
    delay_compensation_s: float = float("nan")
    intensity_score_compensated: float = float("nan")
    map_score_compensated: float = float("nan")
    map_score_layer_compensated: float = float("nan")
    intensity_score_gain_corrected: float = float("nan")
    map_score_gain_corrected: float = float("nan")
    map_score_layer_gain_corrected: float = float("nan")
    location_error_deg: float = float("nan")
    location_error_compensated_deg: float = float("nan")
    centroid_shift_deg: float = float("nan")
    centroid_shift_compensated_deg: float = float("nan")
    abs_centroid_shift_deg: float = float("nan")
    abs_centroid_shift_compensated_deg: float = float("nan")
    n_crossings: int = 0
    n_missed: int = 0
    n_missed_compensated: int = 0
    intensity_score_nothing: float = float("nan")
    intensity_score_perfect: float = float("nan")
    map_score_nothing: float = float("nan")
    map_score_perfect: float = float("nan")
    map_score_layer_nothing: float = float("nan")
    map_score_layer_perfect: float = float("nan")
    compensated_file: str = ""


@dataclass
class Report:
    """What `analyze` did: the trials, the table rows, the files written, what was skipped."""

    out: Path
    trials: list = field(default_factory=list)
    table: list = field(default_factory=list)
    skipped: list = field(default_factory=list)      # (path, one-line reason)
    derived: list = field(default_factory=list)      # compensated copies found in DIR
    other: list = field(default_factory=list)        # valid sessions without a reference
    duplicates: list = field(default_factory=list)   # (path, original): copies not counted
    splits: list = field(default_factory=list)       # (label, [row names]): one label, several tasks
    files: list = field(default_factory=list)
    n_valid: int = 0
    patients: list = field(default_factory=list)     # paths of simulated patients' sessions (apart)
    recovery: list = field(default_factory=list)     # per raw patient trial (RECOVERY_COLUMNS)
    recovery_table: list = field(default_factory=list)   # per task: the waterfall
    unpaired_twins: list = field(default_factory=list)
    incomplete: list = field(default_factory=list)   # table_trials.Incomplete: kept out of Table I
    judged_by_events: list = field(default_factory=list)   # old files whose task was not found


def _fam_info(sessions):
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


def _task_key(label):
    return (_TASK_ORDER.index(label) if label in _TASK_ORDER else len(_TASK_ORDER), label)


#: A row name's suffix when one task label holds several task definitions (see `_task_rows`).
_ROW_SUFFIX = re.compile(r"(.*)@([0-9a-f]{8,64}|nohash)", re.DOTALL)


def _row_key(name):
    """The order of Table I's rows: `_task_key` of the row name's label part, then its
    ``@<hash>`` suffix (the plain label, the most common definition, first)."""
    m = _ROW_SUFFIX.fullmatch(name)
    label, suffix = (m.group(1), m.group(2)) if m else (name, "")
    return (*_task_key(label), suffix)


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


def _task_rows(sessions, identity=None):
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
            splits.append((label, sorted(names.values(), key=_row_key)))
    return {name: rows[name] for name in sorted(rows, key=_row_key)}, sorted(splits, key=lambda x: _task_key(x[0]))


# --------------------------------------------------------------------------- writing

def _atomic_bytes(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, data)


def _fmt(x, digits=6):
    if isinstance(x, str):
        return x
    if x is None:
        return ""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    x = float(x)
    return "" if not math.isfinite(x) else f"{x:.{digits}g}"


def _write_csv(path, columns, rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in columns])
    return _atomic_bytes(path, buf.getvalue().encode("utf-8"))


def _md_table(columns, rows, digits=3):
    def cell(v):
        if isinstance(v, str):
            return v
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        return "n/a" if v is None or not math.isfinite(float(v)) else f"{float(v):.{digits}f}"
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(cell(r[c]) for c in columns) + " |")
    return "\n".join(lines) + "\n"


#: PNG resolution of every figure; a PDF keeps the figure's own dpi for its images.
PNG_DPI = 150


def _save_figure(fig, out, stem):
    """``<stem>.png`` and ``<stem>.pdf`` of ``fig``, cropped to its tight bounding box.

    ``savefig(bbox_inches="tight")`` on a figure with a layout engine draws it twice per
    file (a dry run for the layout and the box, then the real one), and saving figures was
    most of `analyze`'s fixed cost (issue 16). Here the layout and the box are computed
    once, at the PNG's dpi, as the PNG's own dry run did (so the PNG is byte for byte what it
    was), and each file is drawn once with them; the PDF's layout moves by less than a point
    (it was laid out with 72 dpi text metrics), which does not show."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    dpi0 = fig.dpi
    engine = fig.get_layout_engine()
    canvas = fig.canvas
    paths = []
    try:
        fig.dpi = PNG_DPI
        renderer = FigureCanvasAgg(fig).get_renderer()
        if engine is not None:
            engine.execute(fig)
        bbox = fig.get_tightbbox(renderer).padded(mpl.rcParams["savefig.pad_inches"])
        fig.set_layout_engine(None)
        for ext, dpi in (("png", PNG_DPI), ("pdf", dpi0)):
            p = Path(out) / f"{stem}.{ext}"
            buf = io.BytesIO()
            fig.savefig(buf, format=ext, dpi=dpi, bbox_inches=bbox)
            _atomic_bytes(p, buf.getvalue())
            paths.append(p)
    finally:
        fig.dpi = dpi0
        fig.set_canvas(canvas)
        if engine is not None:
            fig.set_layout_engine(engine)
    return paths


def _pyplot():
    """pyplot on the Agg backend, for `compare` and the bench scripts (`analyze` draws on
    `_figure` s, outside pyplot)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _figure(**kwargs):
    """A figure outside pyplot (no global figure registry to close it from), drawn by Agg:
    `analyze` never needs a display."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _extent(pe, se):
    hp = (pe[1] - pe[0]) / 2 if len(pe) > 1 else 1.0
    hs = (se[1] - se[0]) / 2 if len(se) > 1 else 1.0
    return [pe[0] - hp, pe[-1] + hp, se[0] - hs, se[-1] + hs]


def _draw_path(ax, alpha_ref, t_s, colour="tab:cyan"):
    """The reference path in PE x SE with arrows and numbered phases (paper Fig. 6)."""
    a = np.asarray(alpha_ref, dtype=float)
    ok = np.all(np.isfinite(a), axis=1)
    a = a[ok]
    if len(a) < 2:
        return
    ax.plot(a[:, 1], a[:, 2], color=colour, lw=1.2)
    wp = phase_waypoints(a, t_s)
    for k in range(len(wp) - 1):
        p0, p1 = wp[k, 1:], wp[k + 1, 1:]
        mid = p0 + 0.55 * (p1 - p0)
        d = p1 - p0
        n = np.linalg.norm(d)
        if n < 1e-9:
            continue
        ax.annotate("", xy=mid + 0.08 * d, xytext=mid - 0.08 * d,
                    arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.5))
        normal = np.array([-d[1], d[0]]) / n
        pos = mid + 5.0 * normal
        ax.text(pos[0], pos[1], str(k + 1), color=colour, fontsize=9, fontweight="bold",
                ha="center", va="center")


def _view_limits(maps, pe, se, paths, pad=12.0):
    """A PE x SE window around where the maps are non-zero and the paths run."""
    mask = np.zeros((len(pe), len(se)), dtype=bool)
    for m in maps:
        mask |= m > 0.01
    pts = [np.column_stack([pe[np.nonzero(mask)[0]], se[np.nonzero(mask)[1]]])] if mask.any() else []
    for a in paths:
        a = np.asarray(a, dtype=float)
        a = a[np.all(np.isfinite(a), axis=1)]
        if len(a):
            pts.append(a[:, 1:])
    if not pts:
        return (pe[0], pe[-1]), (se[0], se[-1])
    p = np.concatenate(pts)
    return ((max(p[:, 0].min() - pad, pe[0]), min(p[:, 0].max() + pad, pe[-1])),
            (max(p[:, 1].min() - pad, se[0]), min(p[:, 1].max() + pad, se[-1])))


def write_fig6(groups, out):
    """Fig. 6: per task, the average drawn map (max over AR) above the reference map."""
    labels = sorted(groups, key=_row_key)
    fig = _figure(figsize=(4.2 * len(labels), 7.4), constrained_layout=True)
    axes = fig.subplots(2, len(labels), squeeze=False)
    im = None
    for j, label in enumerate(labels):
        sessions = groups[label]
        s0 = sessions[0]
        pe, se = s0.pe_deg, s0.se_deg
        drawn = np.mean([s.map.max(axis=0) for s in sessions], axis=0)
        ref = np.mean([s.reference_map.max(axis=0) for s in sessions], axis=0)
        t_s = float(s0.metadata.get("t_s", 0.01))
        xlim, ylim = _view_limits([drawn, ref], pe, se, [s0.alpha_ref_deg])
        for i, (m, title) in enumerate(((drawn, f"{label}: average drawn map (n = {len(sessions)})"),
                                        (ref, f"{label}: reference map"))):
            ax = axes[i, j]
            im = ax.imshow(m.T, origin="lower", extent=_extent(pe, se), cmap="hot", vmin=0, vmax=1,
                           interpolation="bilinear", aspect="auto")
            _draw_path(ax, s0.alpha_ref_deg, t_s)
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("PE (deg)")
            ax.set_ylabel("SE (deg)")
    fig.suptitle("Fig. 6: discomfort maps, maximum over AR (AR locked at 0); the robot's path "
                 "with its numbered phases", fontsize=11)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.6, label="discomfort")
    paths = _save_figure(fig, out, "fig6")
    return paths


def write_fig7(groups, out, n_points=201):
    """Fig. 7: mean and spread of input and reference intensity over normalised time."""
    labels = sorted(groups, key=_row_key)
    fig = _figure(figsize=(4.5 * len(labels), 3.8), constrained_layout=True)
    axes = fig.subplots(1, len(labels), squeeze=False)
    u = np.linspace(0.0, 1.0, n_points)
    for j, label in enumerate(labels):
        ax = axes[0, j]
        inp, ref = [], []
        for s in groups[label]:
            t = s.t
            if len(t) < 2 or t[-1] <= t[0]:
                continue
            x = (t - t[0]) / (t[-1] - t[0])
            for series, out_list in ((s.intensity, inp), (s.reference_intensity, ref)):
                y = np.asarray(series, dtype=float)
                ok = np.isfinite(y)
                out_list.append(np.interp(u, x[ok], y[ok]) if ok.sum() >= 2 else np.full_like(u, np.nan))
        for data, colour, name in ((ref, "tab:blue", "reference"), (inp, "tab:red", "input (button)")):
            if not data:
                continue
            d = np.array(data)
            mean = np.nanmean(d, axis=0)
            sd = np.nanstd(d, axis=0, ddof=1) if len(d) > 1 else np.zeros_like(mean)
            ax.fill_between(u, np.clip(mean - sd, 0, 1), np.clip(mean + sd, 0, 1), color=colour, alpha=0.2, lw=0)
            ax.plot(u, mean, color=colour, lw=1.5, label=f"{name}, mean ± 1 sd")
        ax.set_title(f"{label} (n = {len(groups[label])})", fontsize=10)
        ax.set_xlabel("normalised time")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(0, 1)
        if j == 0:
            ax.set_ylabel("discomfort intensity")
            ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Fig. 7: input and reference intensity over normalised trial time", fontsize=11)
    paths = _save_figure(fig, out, "fig7")
    return paths


def write_strain(groups, strain_path, out):
    """``strain.png``/``.pdf`` (``analyze --strain-map FILE``): per task, maximum over AR of the
    average drawn map, of the strain map (partner layout, normalised: `bullet_therapy.storage.strain_map`)
    and of their combination (per cell the larger of the two); grey: no strain node there."""
    import warnings

    from ..storage.strain_map import load_for_grid

    import matplotlib

    cmap = matplotlib.colormaps["hot"].with_extremes(bad="#9e9e9e")
    labels = sorted(groups, key=_row_key)
    fig = _figure(figsize=(12.6, 3.9 * len(labels)), constrained_layout=True)
    axes = fig.subplots(len(labels), 3, squeeze=False)
    im = None
    for i, label in enumerate(labels):
        sessions = groups[label]
        s0 = sessions[0]
        pe, se = s0.pe_deg, s0.se_deg
        strain = load_for_grid(strain_path, (s0.ar_deg, pe, se))
        drawn = np.mean([s.map for s in sessions], axis=0)
        t_s = float(s0.metadata.get("t_s", 0.01))
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)        # all-NaN columns: NaN
            panels = ((drawn.max(axis=0), f"{label}: average drawn map (n = {len(sessions)})"),
                      (np.nanmax(strain.values, axis=0), "strain map (normalised)"),
                      (np.nanmax(strain.combined_with(drawn), axis=0), "combined (max of the two)"))
        for j, (m, title) in enumerate(panels):
            ax = axes[i, j]
            im = ax.imshow(m.T, origin="lower", extent=_extent(pe, se), cmap=cmap, vmin=0, vmax=1,
                           interpolation="nearest", aspect="auto")
            _draw_path(ax, s0.alpha_ref_deg, t_s)
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("PE (deg)")
            ax.set_ylabel("SE (deg)")
    fig.suptitle(f"Discomfort and strain ({Path(strain_path).name}, divided by its maximum "
                 f"{strain.scale:.4g}), maximum over AR", fontsize=11)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.6, label="level (0-1)")
    paths = _save_figure(fig, out, "strain")
    return paths


def write_fig4(session, out, n_snapshots=5, stem=None):
    """A Fig. 4-style figure of one trial: the map drawn so far at ``n_snapshots`` times (max
    over AR; the current state a filled red dot, the previous snapshots' states hollow
    circles), the input i(t), and PE and SE over time. Returns the files written."""
    s = session
    t, alpha, x = s.t, s.alpha_hat_deg, s.intensity
    meta = s.metadata
    n = len(t)
    if n == 0:
        raise ValueError(f"{s.path}: no samples to draw")
    idx = np.unique(np.linspace(0, n - 1, n_snapshots + 1).round().astype(int)[1:])
    ar = s.ar_deg
    resolution = float(meta.get("resolution_deg", ar[1] - ar[0] if len(ar) > 1 else 4.0))
    m = DiscomfortMap(resolution, tuple(meta.get("widths_deg", (60.0, 25.0, 25.0))))
    shifted = compensated_intensity(t, x, float(meta.get("delay_compensation_s", 0.0)))
    snaps = []
    k0 = 0
    for k in idx:
        for a, i in zip(alpha[k0:k + 1].tolist(), shifted[k0:k + 1].tolist()):
            if i == i and i > 0:
                m.update(a, i)
        k0 = k + 1
        snaps.append(m.max_over_ar().copy())
    pe, se = s.pe_deg, s.se_deg
    fig = _figure(figsize=(3.2 * len(idx), 8.4), constrained_layout=True)
    gs = fig.add_gridspec(3, len(idx), height_ratios=[2.2, 1, 1])
    xlim, ylim = _view_limits(snaps[-1:] + [s.reference_map.max(axis=0)], pe, se, [alpha])
    for j, (k, snap) in enumerate(zip(idx, snaps)):
        ax = fig.add_subplot(gs[0, j])
        ax.imshow(snap.T, origin="lower", extent=_extent(pe, se), cmap="hot", vmin=0, vmax=1,
                  interpolation="bilinear", aspect="auto")
        for kk in idx[:j]:
            ax.plot(alpha[kk, 1], alpha[kk, 2], "o", mfc="none", mec="tab:red", ms=7)
        ax.plot(alpha[k, 1], alpha[k, 2], "o", color="tab:red", ms=7)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_title(f"t = {t[k]:.1f} s", fontsize=10)
        ax.set_xlabel("PE (deg)")
        if j == 0:
            ax.set_ylabel("SE (deg)")
    ax_i = fig.add_subplot(gs[1, :])
    ax_i.plot(t, x, color="tab:red", lw=1.2, label="input i(t)")
    if np.any(np.isfinite(s.reference_intensity)):
        ax_i.plot(t, s.reference_intensity, color="tab:blue", lw=1.0, alpha=0.7, label="reference")
    felt = s.arrays.get("felt_intensity")
    if felt is not None and np.any(np.isfinite(felt)):
        ax_i.plot(t, felt, color="tab:green", lw=1.0, alpha=0.8, label="felt (simulated patient)")
    for k in idx:
        ax_i.axvline(t[k], color="grey", lw=0.6, ls=":")
    ax_i.set_ylabel("intensity")
    ax_i.set_ylim(-0.02, 1.02)
    ax_i.set_xlim(t[0], t[-1])
    ax_i.legend(fontsize=8, loc="upper right")
    ax_a = fig.add_subplot(gs[2, :], sharex=ax_i)
    ax_a.plot(t, alpha[:, 1], label="PE")
    ax_a.plot(t, alpha[:, 2], label="SE")
    for k in idx:
        ax_a.axvline(t[k], color="grey", lw=0.6, ls=":")
    ax_a.set_xlabel("time (s)")
    ax_a.set_ylabel("angle (deg)")
    ax_a.legend(fontsize=8, loc="upper right")
    rec = meta.get("recovery") or {}
    f3 = lambda v: "n/a" if v is None else f"{float(v):.3f}"  # noqa: E731 - null: an empty region
    caption = (f"\nrecovery error {f3(rec.get('error'))} (floor {f3(rec.get('floor'))}: an ideal patient's own) "
               f"against patient {meta['patient']['name']}'s latent field" if rec and meta.get("patient") else "")
    fig.suptitle(f"{s.path.name}: the map as it was drawn (max over AR), the input, PE and SE "
                 f"(AR locked at 0){caption}", fontsize=11)
    paths = _save_figure(fig, out, stem or s.path.stem)
    return paths


# --------------------------------------------------------------------------- simulated patients

#: ``recovery.csv``: one row per raw patient trial (DESIGN.md section 5); every error is over
#: the raw trial's region. ``<step>``: the recovery error after that correction alone (``all``:
#: the calibrated twin with delay and gain), NaN where it could not be made.
RECOVERY_COLUMNS = ("file", "participant", "patient", "task", "run", "seed", "region_cells", "floor", "raw",
                    "delay", "gain", "gh", "all", "delay_gain", "over_corrected", "fam_delay_s", "fam_gain",
                    "true_delay_s", "true_gain", "gh_offset_mm", "twin_file", "twin_calibrated",
                    "twin_residual_mm", "location_error_deg", "location_error_delay_deg",
                    "n_crossings", "n_missed")
#: ``recovery_tasks.csv``, one row per task: `recovery.waterfall`'s columns.
RECOVERY_TABLE_COLUMNS = ("task", "n", "raw", "floor") + tuple(
    f"{step}{k}" for step in STEPS for k in ("", "_share", "_verdict", "_n", "_n_over")) + (
    "target", "location_error_deg_mean", "location_error_delay_deg_mean")


def _is_patient(s):
    return isinstance(s.metadata.get("patient"), dict)


def _is_twin(meta):
    """A calibrated twin: calibrated before its task (``gh_calibration``), or planned as one
    by a study (so that it is one even before the calibration is wired in)."""
    study = meta.get("study") if isinstance(meta.get("study"), dict) else {}
    return meta.get("gh_calibration") is not None or bool(study.get("calibrated_twin"))


def _patient_fam_info(sessions):
    """(participant, patient name) -> (delay_s, gain) from the patient's (first)
    familiarisation: the only source of the corrections, never the latent field."""
    info = {}
    for s in sorted(sessions, key=lambda s: (str(s.metadata.get("participant")), s.metadata.get("run", 0))):
        fam = s.metadata.get("familiarisation")
        key = (str(s.metadata.get("participant")), s.metadata["patient"].get("name"))
        if isinstance(fam, dict) and key not in info:
            d, g = fam.get("delay_s"), fam.get("gain")
            info[key] = (float(d) if isinstance(d, (int, float)) else math.nan,
                         float(g) if isinstance(g, (int, float)) else math.nan)
    return info


def _rel(s, directory):
    try:
        return s.path.resolve().relative_to(Path(directory).resolve()).as_posix()
    except ValueError:
        return s.path.name


def _grid(s):
    meta = s.metadata
    ar = s.ar_deg
    return (float(meta.get("resolution_deg", ar[1] - ar[0] if len(ar) > 1 else 4.0)),
            tuple(meta.get("widths_deg", (60.0, 25.0, 25.0))), float(meta.get("support_threshold", 0.01)))


def _plain_or_none(x):
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def _recovery_copy(src, delay_s, gain, region, true_map, floor, raw_rel, twin_rel, target, memo=None):
    """``src`` (the raw trial or its twin) with the familiarisation delay and/or gain removed
    (`compensate`), its metadata's ``recovery`` re-scored over the RAW trial's ``region`` and
    the corrections recorded (``recovery_correction``), written as a full session file at
    ``target``; returns the corrected map."""
    arrays, metadata = compensate(src, delay_s, "familiarisation", gain=gain, memo=memo)
    error = recovery_error(arrays["map"], true_map, region)
    loc = location_shifts(arrays["alpha_hat_deg"], arrays["felt_intensity"], drawn_intensity(arrays, metadata))
    metadata["recovery"] = {"error": _plain_or_none(error), "floor": _plain_or_none(floor),
                            "region_cells": int(np.count_nonzero(region)), "region_of": raw_rel,
                            "location_error_deg": _plain_or_none(loc["location_error_deg"])}
    metadata["recovery_correction"] = {"delay_s": float(delay_s), "delay_source": "familiarisation",
                                       "gain": float(gain), "gain_source": "familiarisation",
                                       "gh_calibration_twin": twin_rel, "scored_over": raw_rel}
    target.parent.mkdir(parents=True, exist_ok=True)
    write_session(target, arrays, metadata, overwrite=True)
    return arrays["map"]


def _recovery_trial(s, twin, fam, directory, out, memo=None):
    """One raw patient trial's waterfall (a `RECOVERY_COLUMNS` row) and the maps the figure
    shows; the corrected copies go under ``out/recovery/<step>/``."""
    meta = s.metadata
    patient = meta["patient"]
    res, widths, threshold = _grid(s)
    # The region is the raw trial's, and stays so for every copy: the twin moves the arm
    # along another true path, but it is judged on where the raw trial's ideal map lies.
    region, ideal = (memo or _NO_MEMO)(recovery_region, s.alpha_true_deg, s.felt_intensity, res, widths,
                                       threshold)
    true_map = s.true_discomfort_map
    rel = _rel(s, directory)
    pid = str(meta.get("participant"))
    d, g = fam.get((pid, patient.get("name")), (math.nan, math.nan))
    has_d, has_g = math.isfinite(d), math.isfinite(g) and g > 0
    floor = recovery_error(ideal, true_map, region)
    resp = patient.get("response") or {}
    off = meta.get("gh_offset_mm") or patient.get("gh_offset_mm")
    row = {c: math.nan for c in RECOVERY_COLUMNS}
    row.update(file=rel, participant=pid, patient=str(patient.get("name")), task=str(meta.get("task")),
               run=int(meta.get("run", 0)), seed=meta.get("seed"), region_cells=int(np.count_nonzero(region)),
               floor=floor, raw=recovery_error(s.map, true_map, region), fam_delay_s=d, fam_gain=g,
               true_delay_s=resp.get("delay_s", math.nan), true_gain=resp.get("gain", math.nan),
               gh_offset_mm=float(np.linalg.norm(off)) if off else math.nan, twin_file="",
               twin_calibrated="", twin_residual_mm=math.nan)
    maps = {"true": true_map, "ideal": ideal, "raw": s.map}
    twin_rel = _rel(twin, directory) if twin is not None else None

    def copy(step, src, delay, gain):
        target = out / "recovery" / step / _rel(src, directory)
        m = _recovery_copy(src, delay, gain, region, true_map, floor, rel, twin_rel if src is twin else None,
                           target, memo)
        row[step] = recovery_error(m, true_map, region)
        maps[step] = m

    if has_d:
        copy("delay", s, d, 1.0)
    if has_g:
        copy("gain", s, 0.0, g)
    if has_d and has_g:
        copy("delay_gain", s, d, g)
    if twin is not None:
        cal = twin.metadata.get("gh_calibration")
        row.update(twin_file=twin_rel, twin_calibrated="yes" if cal is not None else "no",
                   twin_residual_mm=(cal or {}).get("residual_mm", math.nan))
        row["gh"] = recovery_error(twin.map, true_map, region)
        maps["gh"] = twin.map
        if has_d and has_g:
            copy("all", twin, d, g)
    row["over_corrected"] = ";".join(k for k in STEPS if row[k] < floor)
    loc = location_shifts(s.alpha_hat_deg, s.felt_intensity, s.intensity)
    row.update(location_error_deg=loc["location_error_deg"], n_crossings=loc["n_crossings"],
               n_missed=loc["n_missed"])
    if has_d:
        row["location_error_delay_deg"] = location_shifts(
            s.alpha_hat_deg, s.felt_intensity, compensated_intensity(s.t, s.intensity, d))["location_error_deg"]
    return row, maps, region


def analyze_recovery(sessions, directory, out, stream=None, memo=None):
    """The simulated patients' part of `analyze` (DESIGN.md section 5; module `recovery`).

    ``sessions``: the patient trials read (familiarisations, raw trials, calibrated twins).
    Each raw trial is paired with its twin (`recovery.pair_twins`), corrected with its
    patient's familiarisation delay and gain, and every error is taken over the raw trial's
    region. Returns ``(per-trial rows, per-task waterfall rows, unpaired twins, figure
    input)``; writes the corrected copies under ``out/recovery/``. ``memo``: the run's
    `MapMemo`."""
    err = stream or sys.stderr
    fam = _patient_fam_info([s for s in sessions if s.metadata.get("familiarisation")])
    trials = [s for s in sessions if not s.metadata.get("familiarisation")
              and np.any(np.isfinite(s.true_discomfort_map))]
    by_id = {str(s.path): s for s in trials}
    pairs, unpaired = pair_twins([{"id": str(s.path), "key": twin_key(s.metadata), "twin": _is_twin(s.metadata),
                                   "order": (int(s.metadata.get("run", 0)), str(s.path))} for s in trials])
    raw = [by_id[i] for i in pairs]
    groups, _ = _task_rows(raw)
    rows, shown = [], None
    bar = ProgressBar("analyze: patients", len(raw), " trials", stream=err)
    for name, group in groups.items():
        for s in sorted(group, key=lambda s: str(s.path)):
            twin = by_id.get(pairs[str(s.path)])
            row, maps, region = _recovery_trial(s, twin, fam, directory, out, memo)
            row["task"] = name
            rows.append(row)
            if shown is None:
                shown = (s, maps, region, row)
            bar.update(len(rows))
    bar.close()
    table = waterfall(rows)
    for t in table:
        mine = [r for r in rows if r["task"] == t["task"]]
        for key in ("location_error_deg", "location_error_delay_deg"):
            t[f"{key}_mean"] = mean_std([r[key] for r in mine])[0]
    return rows, table, [by_id[i] for i in unpaired], shown


def write_recovery_figure(shown, out, stem="recovery"):
    """One patient trial: the latent field beside the ideal patient's map, the drawn map and
    the corrected ones (maximum over AR, AR locked at 0), the raw trial's region outlined,
    each with its recovery error over that region. Returns the files written."""
    s, maps, region, row = shown
    panels = [("true", "latent field (true)"), ("ideal", "ideal patient (floor)"), ("raw", "drawn (raw)")]
    panels += [(k, STEP_TITLES[k]) for k in ("delay_gain", "all") if k in maps]
    pe, se = s.pe_deg, s.se_deg
    fig = _figure(figsize=(3.6 * len(panels), 3.9), constrained_layout=True)
    axes = fig.subplots(1, len(panels), squeeze=False)
    flat = [maps[k].max(axis=0) for k, _ in panels]
    xlim, ylim = _view_limits(flat, pe, se, [s.alpha_true_deg])
    outline = region.any(axis=0).astype(float)
    im = None
    for ax, (key, title), m in zip(axes[0], panels, flat):
        im = ax.imshow(m.T, origin="lower", extent=_extent(pe, se), cmap="hot", vmin=0, vmax=1,
                       interpolation="bilinear", aspect="auto")
        ax.contour(pe, se, outline.T, levels=[0.5], colors="tab:cyan", linewidths=0.8)
        a = s.alpha_true_deg
        ax.plot(a[:, 1], a[:, 2], color="white", lw=0.6, alpha=0.6)
        e = row["floor"] if key == "ideal" else row.get(key, math.nan) if key != "true" else None
        shown_e = "" if e is None else f"\nrecovery error {e:.3f}" if math.isfinite(e) else "\nrecovery error n/a"
        ax.set_title(title + shown_e, fontsize=9)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_xlabel("PE (deg)")
    axes[0, 0].set_ylabel("SE (deg)")
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="discomfort")
    fig.suptitle(f"{s.path.name} (patient {row['patient']}): maps (max over AR); cyan: the raw trial's "
                 "region, white: the true path", fontsize=10)
    paths = _save_figure(fig, out, stem)
    return paths


def _pct(x):
    return "n/a" if not isinstance(x, (int, float)) or not math.isfinite(x) else f"{100 * x:.0f} %"


def recovery_md(table, rows, unpaired, directory):
    """``recovery.md``: the waterfall per task, then what the columns mean."""
    f3 = lambda v: "n/a" if not isinstance(v, (int, float)) or not math.isfinite(v) else f"{v:.3f}"  # noqa: E731

    def cell(t, step):
        mark = {"over-correction": ", **over-correction**", "worse": ", worse"}.get(t[f"{step}_verdict"], "")
        return f"{f3(t[step])} ({_pct(t[f'{step}_share'])}{mark})"

    steps = ("delay", "gain", "gh", "all")
    lines = ["| task | n | raw | " + " | ".join(STEP_TITLES[k] for k in steps) + " | floor | "
             f"target (all >= {100 * TARGET_SHARE:.0f} %) | {STEP_TITLES['delay_gain']} |",
             "|---|---|---|" + "---|" * len(steps) + "---|---|---|"]
    for t in table:
        lines.append(f"| {t['task']} | {t['n']} | {f3(t['raw'])} | " + " | ".join(cell(t, k) for k in steps)
                     + f" | {f3(t['floor'])} | {t['target']} | {cell(t, 'delay_gain')} |")
    n_uncal = sum(r["twin_calibrated"] == "no" for r in rows)
    n_notwin = sum(not r["twin_file"] for r in rows)
    notes = ["", "Recovery error: RMSE of a map against the patient's latent field over the cells where an "
             "ideal patient's map (pressing exactly what they feel, no delay, drawn at the true state) "
             "exceeds the support threshold; the region is the RAW trial's, shared by every corrected "
             "copy and by the calibrated twin. Floor: the ideal patient's own error. Each cell: the mean "
             "over trials and, in brackets, the share of the gap (raw - floor) closed, pooled over trials "
             "and counting the distance to the floor on either side (`bullet_therapy.recovery`): a "
             "correction that ends below the floor is **over-correction** (eq. 2's maximum rewards "
             "inflated presses), never success, and one that ends further below the floor than raw "
             "was above it scores < 0.",
             "",
             "Corrections, each alone on the raw trial: *+ delay* the patient's familiarisation delay "
             "(the map rebuilt from the press at t + delay), *+ gain* divided by their familiarisation "
             "gain and clipped to 1, *+ GH calibration* the calibrated twin (same patient and seed, "
             "`--calibrate-shoulder`) as drawn; *all together* the twin with delay and gain; *delay + "
             "gain* both without the twin. Nothing is taken from the latent field."]
    if n_uncal:
        notes += ["", f"{n_uncal} calibrated twin(s) carry no calibration (`gh_calibration` null): they ran "
                  "without one, so there *+ GH calibration* is the raw trial again."]
    if n_notwin:
        notes += ["", f"{n_notwin} raw trial(s) without a calibrated twin (no GH step, no *all together*)."]
    if unpaired:
        notes += ["", f"{len(unpaired)} calibrated twin(s) without their raw trial (not scored): "
                  + ", ".join(f"`{_rel(s, directory)}`" for s in unpaired)]
    over = [(r["file"], r["over_corrected"]) for r in rows if r["over_corrected"]]
    if over:
        notes += ["", f"Trials with a corrected error below their floor: {len(over)} of {len(rows)} "
                  "(`over_corrected` in recovery.csv)."]
    loc = ["", "Along-path location error of the presses against what the patient felt (`felt_intensity`; "
           "DESIGN.md section 5, deg, mean over trials), raw -> with the familiarisation delay removed:", "",
           "| task | location error raw | with delay removed |", "|---|---|---|"]
    loc += [f"| {t['task']} | {f3(t['location_error_deg_mean'])} | {f3(t['location_error_delay_deg_mean'])} |"
            for t in table]
    return "\n".join(lines + notes + loc) + "\n"


# --------------------------------------------------------------------------- the command

def _selected(path, selectors):
    if selectors is None:
        return False
    if len(selectors) == 0:
        return True
    name = Path(path).name
    return any(sel in name or sel == str(path) for sel in selectors)


def analyze(directory, out, fig4=None, delay_source="fam", stream=None, strain_map=None):
    """Analyse every session under ``directory`` into the report folder ``out``.

    ``fig4``: None (no Fig. 4), [] (one per reference trial) or file-name fragments
    selecting trials. ``delay_source``: ``"fam"`` (the participant's familiarisation delay;
    a participant without one is not compensated) or ``"response"`` (each trial's own
    `metrics.response_delay`, fitted on the trial itself). Returns a `Report`; broken files
    are named on ``stream`` (stderr), one line each.

    A file that holds the same trial as an earlier one (in `find_sessions`' order: a symbolic
    link to it, or a copy with the same arrays and metadata, `content_key`) is skipped with
    one line on ``stream`` and listed in ``Report.duplicates``. Trials are grouped into
    Table I's rows by task label and task definition (`_task_rows`); a label split into
    several rows is said in one line on ``stream``.
    """
    err = stream or sys.stderr
    directory = Path(directory)
    out = Path(out)
    if delay_source not in DELAY_SOURCES:
        raise UsageError(f"bullet-therapy analyze: --delay-source: expected one of {', '.join(DELAY_SOURCES)}, "
                         f"got {delay_source!r}")
    if not directory.is_dir():
        raise UsageError(f"bullet-therapy analyze: {directory}: no such folder")
    if out.resolve() == directory.resolve():
        raise UsageError("bullet-therapy analyze: --out: the report folder must not be the study folder "
                         "itself (derived files are never written beside the trials)")
    report = Report(out=out)
    memo = MapMemo()
    sessions = []
    seen_files, seen_contents = {}, {}      # resolved path / content key -> the first file
    for path in find_sessions(directory, exclude=[out]):
        original = seen_files.get(path.resolve())
        if original is None:
            try:
                s = read_session(path)
            except SessionFileError as e:
                report.skipped.append((path, str(e)))
                print(f"analyze: skipped {e}", file=err)
                continue
            if is_derived(s.metadata):
                report.derived.append(path)   # a compensated copy from an earlier report
                continue
            original = seen_contents.setdefault(content_key(s), path)
        if original != path:
            report.duplicates.append((path, original))
            print(f"analyze: skipped {_shown(path, directory)}: a duplicate of "
                  f"{_shown(original, directory)}", file=err)
            continue
        seen_files[path.resolve()] = path
        sessions.append(s)
    report.n_valid = len(sessions)
    if not sessions:
        return report
    out.mkdir(parents=True, exist_ok=True)

    # A simulated patient answers their own latent field, not the task's reference: their
    # trials never enter Table I's rows (reported apart, `analyze_recovery`).
    patients = [s for s in sessions if _is_patient(s)]
    report.patients = [s.path for s in patients]
    sessions = [s for s in sessions if not _is_patient(s)]
    fam = _fam_info([s for s in sessions if s.metadata.get("familiarisation")])
    report.other = [s.path for s in sessions if not _has_reference(s)]
    finder = TaskFinder()
    groups, report.splits = _task_rows([s for s in sessions if _has_reference(s)], finder.identity)
    for label, names in report.splits:
        print(f"analyze: task {label}: {len(names)} different task definitions (task_sha256): "
              f"reported as rows {', '.join(names)}", file=err)
    # A trial cut short is counted in its row's n_incomplete, never in its n and means.
    groups, report.incomplete, report.judged_by_events = split_incomplete(groups, finder)
    for name, group in groups.items():
        for s in group:
            report.trials.append(_analyse_trial(s, directory, out, fam, delay_source, name, memo))
    for name in groups:
        report.table.append({**_table_row(name, [r for r in report.trials if r.task == name]),
                             "n_incomplete": sum(x.row == name for x in report.incomplete)})
    groups = {name: group for name, group in groups.items() if group}

    columns = TABLE1_COLUMNS + TABLE1_READINGS + TABLE1_EXTRA + TABLE1_COMPLETENESS
    report.files.append(_write_csv(out / "table1.csv", columns, report.table))
    md = _md_table(columns, report.table)
    report.files.append(_atomic_bytes(out / "table1.md", md.encode("utf-8")))
    rows = [{c: getattr(r, c) if c != "file" else r.rel for c in DELAY_COLUMNS} for r in report.trials]
    report.files.append(_write_csv(out / "delays.csv", DELAY_COLUMNS, rows))
    if groups:
        report.files += write_fig6(groups, out)
        report.files += write_fig7(groups, out)
    if strain_map is not None:
        # free-mode trials only: one panel row of them all
        report.files += write_strain(groups or {"all trials": sessions + patients}, strain_map, out)
    if fig4 is not None:
        # the functionality test (free mode with a simulated patient) is a patient trial
        chosen = [s for s in sessions + patients if _selected(s.path, fig4)]
        if fig4 and not chosen:
            print(f"analyze: --fig4: no session file matches {' '.join(fig4)}", file=err)
        for s in chosen:
            report.files += write_fig4(s, out / "fig4")
    recovery_text = ""
    if patients:
        report.recovery, report.recovery_table, report.unpaired_twins, shown = analyze_recovery(
            patients, directory, out, err, memo)
        report.files.append(_write_csv(out / "recovery.csv", RECOVERY_COLUMNS, report.recovery))
        report.files.append(_write_csv(out / "recovery_tasks.csv", RECOVERY_TABLE_COLUMNS, report.recovery_table))
        recovery_text = recovery_md(report.recovery_table, report.recovery, report.unpaired_twins, directory)
        report.files.append(_atomic_bytes(out / "recovery.md", (
            "# Simulated patients: recovery of the latent field\n\n" + recovery_text).encode("utf-8")))
        if shown is not None:
            report.files += write_recovery_figure(shown, out)
    report.files.append(_write_report_md(report, md, delay_source, directory, recovery_text))
    return report


def _shown(path, directory):
    """``path`` as the study names it: relative to ``directory`` when inside it."""
    try:
        return Path(path).relative_to(directory).as_posix()
    except ValueError:
        return str(path)


def _analyse_trial(s, directory, out, fam, delay_source, row=None, memo=None):
    """One reference trial: its stored scores, floor and ceiling, location, and the
    compensated copies (written under ``out``). ``row``: its Table I row name (`_task_rows`;
    by default its task label). ``memo``: the run's `MapMemo`."""
    memo = memo or _NO_MEMO
    try:
        rel = s.path.resolve().relative_to(directory.resolve()).as_posix()
    except ValueError:      # reached through a symbolic link from outside
        rel = s.path.name
    pid = str(s.metadata.get("participant"))
    t, alpha, ref_i = s.t, s.alpha_hat_deg, s.reference_intensity
    threshold = float(s.metadata.get("support_threshold", 0.01))
    fd, fg = fam.get(pid, (math.nan, math.nan))
    task = str(s.metadata.get("task")) if row is None else row
    r = TrialResult(s.path, rel, pid, task, int(s.metadata.get("run", 0)),
                    s.n_samples, float(t[-1] - t[0]) if len(t) else 0.0, float(s.intensity_score),
                    float(s.map_score), stored_layer_score(s),
                    response_delay(t, ref_i, s.intensity), fd, fg)
    ar = s.ar_deg
    resolution = float(s.metadata.get("resolution_deg", ar[1] - ar[0] if len(ar) > 1 else 4.0))
    b = memo(baselines, alpha, ref_i, s.reference_map, resolution,
             tuple(s.metadata.get("widths_deg", (60.0, 25.0, 25.0))), threshold)
    for k, v in b.items():
        setattr(r, k, v)
    raw = location_shifts(alpha, ref_i, s.intensity)
    r.location_error_deg = raw["location_error_deg"]
    r.centroid_shift_deg = raw["centroid_shift_deg"]
    r.abs_centroid_shift_deg = raw["abs_centroid_shift_deg"]
    r.n_crossings, r.n_missed = raw["n_crossings"], raw["n_missed"]
    if delay_source == "fam":
        use, source = fd, "familiarisation"
    else:
        use, source = r.delay_s, "response_delay"
    if not math.isfinite(use):
        return r                    # not compensated (no familiarisation delay)
    arrays, metadata = compensate(s, use, source, memo=memo)
    target = out / "compensated" / rel
    target.parent.mkdir(parents=True, exist_ok=True)
    write_session(target, arrays, metadata, overwrite=True)
    r.delay_compensation_s = use
    r.intensity_score_compensated = float(arrays["intensity_score"])
    r.map_score_compensated = float(arrays["map_score"])
    r.map_score_layer_compensated = float(arrays["map_score_layer"])
    r.compensated_file = target.relative_to(out).as_posix()
    shifted = compensated_intensity(t, s.intensity, use)
    comp = location_shifts(alpha, ref_i, shifted)       # gain-invariant: once for both copies
    r.location_error_compensated_deg = comp["location_error_deg"]
    r.centroid_shift_compensated_deg = comp["centroid_shift_deg"]
    r.abs_centroid_shift_compensated_deg = comp["abs_centroid_shift_deg"]
    r.n_missed_compensated = comp["n_missed"]
    if math.isfinite(fg) and fg > 0:
        arrays, metadata = compensate(s, use, source, gain=fg, memo=memo)
        target = out / "gain_compensated" / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        write_session(target, arrays, metadata, overwrite=True)
        r.intensity_score_gain_corrected = float(arrays["intensity_score"])
        r.map_score_gain_corrected = float(arrays["map_score"])
        r.map_score_layer_gain_corrected = float(arrays["map_score_layer"])
    return r


def _table_row(label, rs):
    """Table I's row of one task: means (and sample sd) over its trials."""
    def mean(key):
        return mean_std([getattr(r, key) for r in rs])[0]

    row = {"task": label, "n_trials": len(rs)}
    for key in ("intensity_score", "map_score", "map_score_compensated", "map_score_layer",
                "map_score_gain_corrected"):
        row[f"{key}_mean"], row[f"{key}_std"] = mean_std([getattr(r, key) for r in rs])
    row["delay_s_mean"] = mean("delay_s")
    for key in ("intensity_score_nothing", "intensity_score_perfect", "map_score_nothing",
                "map_score_perfect", "map_score_layer_nothing", "map_score_layer_perfect"):
        row[key] = mean(key)
    for key in ("location_error", "centroid_shift", "abs_centroid_shift"):
        row[f"{key}_deg_mean"] = mean(f"{key}_deg")
        row[f"{key}_compensated_deg_mean"] = mean(f"{key}_compensated_deg")
    for key in ("intensity_score_compensated", "map_score_layer_compensated",
                "intensity_score_gain_corrected", "map_score_layer_gain_corrected"):
        row[f"{key}_mean"] = mean(key)
    for key in ("n_crossings", "n_missed", "n_missed_compensated"):
        row[key] = int(sum(getattr(r, key) for r in rs))
    row["n_not_compensated"] = int(sum(not math.isfinite(r.delay_compensation_s) for r in rs))
    return row


def _write_report_md(report, table_md, delay_source, directory, recovery_text=""):
    lines = ["# Study report", "",
             f"{report.n_valid} valid session file(s): {len(report.trials)} trial(s) with a reference, "
             f"{len(report.other)} without (familiarisation, free mode)"
             + (f", {len(report.patients)} of simulated patients (reported apart, below)." if report.patients
                else ".")]
    if report.skipped:
        lines += ["", f"Skipped {len(report.skipped)} broken file(s):", ""]
        lines += [f"- {reason}" for _, reason in report.skipped]
    if report.derived:
        lines += ["", f"Ignored {len(report.derived)} delay-compensated copy(ies) found in the folder."]
    if report.duplicates:
        lines += ["", f"Ignored {len(report.duplicates)} duplicate file(s) (a symbolic link to, or a copy "
                  "with the same arrays and metadata as, a file already read; not counted as trials):", ""]
        lines += [f"- `{_shown(p, directory)}`: a duplicate of `{_shown(o, directory)}`"
                  for p, o in report.duplicates]
    for label, names in report.splits:
        lines += ["", f"Task {label}: {len(names)} different task definitions (`task_sha256`), reported as "
                  f"separate rows {', '.join(names)} (the most common definition keeps the plain label)."]
    lines += incomplete_md(report.incomplete, report.judged_by_events, lambda p: _shown(p, directory))
    f3 = lambda v: "n/a" if v is None or not math.isfinite(float(v)) else f"{float(v):.3f}"  # noqa: E731
    lines += ["", "## Table I with each score's floor and ceiling", "",
              "Mean ± sample sd (ddof = 1) over trials of the scores stored in the files (RMSE, lower "
              "is better). Beside each, what the same paths give when nothing is pressed (i = 0) and "
              "for a perfect participant (i = i_ref, no delay): a score can only be read against "
              "that range. *Map (3-D)* is over the whole grid where either map exceeds the support "
              "threshold; *map (layer)* is the PE x SE layer at AR = 0 (DESIGN.md section 5).", "",
              "| task | n | intensity | nothing / perfect | map (3-D) | nothing / perfect | "
              "map (layer) | nothing / perfect | delay (s) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in report.table:
        lines.append(
            f"| {r['task']} | {r['n_trials']} | {f3(r['intensity_score_mean'])} ± {f3(r['intensity_score_std'])} | "
            f"{f3(r['intensity_score_nothing'])} / {f3(r['intensity_score_perfect'])} | "
            f"{f3(r['map_score_mean'])} ± {f3(r['map_score_std'])} | "
            f"{f3(r['map_score_nothing'])} / {f3(r['map_score_perfect'])} | "
            f"{f3(r['map_score_layer_mean'])} ± {f3(r['map_score_layer_std'])} | "
            f"{f3(r['map_score_layer_nothing'])} / {f3(r['map_score_layer_perfect'])} | "
            f"{f3(r['delay_s_mean'])} |")
    source = ("each participant's familiarisation delay" if delay_source == "fam"
              else "each trial's own response delay (fitted on the trial it corrects)")
    lines += ["", "## Where discomfort is drawn, and delay compensation", "",
              f"Compensation removes {source}. Along the path's arc length in PE-SE, per crossing of "
              "a reference region: the leading-edge shift (drawn minus reference, where each first "
              "reaches half its own peak) and the centroid shift; positive = drawn late. Per trial the "
              "median over crossings, here the mean over trials (deg). Gain-invariant.", "",
              "| task | location error raw -> compensated | cut | abs. centroid shift raw -> compensated | "
              "cut | centroid shift (signed) raw -> compensated | crossings (missed raw / compensated) |",
              "|---|---|---|---|---|---|---|"]

    def pct(a, b):
        ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in (a, b)) and b > 0
        return f"{100 * (1 - a / b):.0f} %" if ok else "n/a"

    for r in report.table:
        lines.append(
            f"| {r['task']} | {f3(r['location_error_deg_mean'])} -> {f3(r['location_error_compensated_deg_mean'])} | "
            f"{pct(r['location_error_compensated_deg_mean'], r['location_error_deg_mean'])} | "
            f"{f3(r['abs_centroid_shift_deg_mean'])} -> {f3(r['abs_centroid_shift_compensated_deg_mean'])} | "
            f"{pct(r['abs_centroid_shift_compensated_deg_mean'], r['abs_centroid_shift_deg_mean'])} | "
            f"{f3(r['centroid_shift_deg_mean'])} -> {f3(r['centroid_shift_compensated_deg_mean'])} | "
            f"{r['n_crossings']} ({r['n_missed']} / {r['n_missed_compensated']}) |")
    lines += ["", "Scores of the compensated copies (delay removed; then the familiarisation gain divided "
              "out too):", "",
              "| task | intensity raw / delay / + gain | map (3-D) raw / delay / + gain | "
              "map (layer) raw / delay / + gain | not compensated |", "|---|---|---|---|---|"]
    for r in report.table:
        lines.append(
            f"| {r['task']} | {f3(r['intensity_score_mean'])} / {f3(r['intensity_score_compensated_mean'])} / "
            f"{f3(r['intensity_score_gain_corrected_mean'])} | {f3(r['map_score_mean'])} / "
            f"{f3(r['map_score_compensated_mean'])} / {f3(r['map_score_gain_corrected_mean'])} | "
            f"{f3(r['map_score_layer_mean'])} / {f3(r['map_score_layer_compensated_mean'])} / "
            f"{f3(r['map_score_layer_gain_corrected_mean'])} | {r['n_not_compensated']} |")
    if recovery_text:
        lines += ["", "## Simulated patients: recovery of the latent field", "",
                  f"{len(report.recovery)} raw patient trial(s), kept out of Table I's rows. Per task, the "
                  "waterfall of corrections (`recovery.md`, `recovery.csv` per trial, `recovery_tasks.csv`, "
                  "`recovery.png`):", "", recovery_text]
    lines += ["", "## All columns (table1.csv)", "", table_md]
    lines += ["## Files", "", "- `table1.csv`, `table1.md`: the table above, every column",
              "- `delays.csv`: per trial: response delay, familiarisation delay and gain, raw and "
              "compensated scores and locations, floor and ceiling",
              "- `fig6.png`/`.pdf`: average drawn maps (maximum over AR) above the reference maps, "
              "the path and its numbered phases",
              "- `fig7.png`/`.pdf`: input and reference intensity over normalised time (mean ± 1 sd)",
              "- `compensated/`: each trial as a full session file with its delay removed "
              "(`delay_compensation_s` in its metadata; map and scores rebuilt)",
              "- `gain_compensated/`: the same with the familiarisation gain divided out too "
              "(`gain_compensation`)"]
    if any(Path(f).name == "strain.png" for f in report.files):
        lines += ["- `strain.png`/`.pdf`: per task, the average drawn map, the strain map (`--strain-map`, "
                  "normalised) and their combination (per cell the larger), maximum over AR"]
    if report.patients:
        lines += ["- `recovery.md`, `recovery.csv`, `recovery_tasks.csv`: simulated patients' recovery "
                  "errors, per trial and per task (the waterfall)",
                  "- `recovery/<delay|gain|delay_gain|all>/`: each patient trial (for `all`, its calibrated "
                  "twin) as a full session file with the corrections applied (`delay_compensation_s`, "
                  "`gain_compensation`, `recovery_correction` in its metadata; `recovery` re-scored over "
                  "the raw trial's region)",
                  "- `recovery.png`/`.pdf`: one patient trial's latent field beside its drawn and corrected maps"]
    lines += [""]
    return _atomic_bytes(report.out / "report.md", "\n".join(lines).encode("utf-8"))


def run_analyze(directory, out, fig4=None, delay_source="fam", stream=None, strain_map=None):
    """``bullet-therapy analyze DIR --out REPORT [--fig4 [FILE ...]] [--delay-source
    fam|response]``; returns the exit status: 0 when at least one valid session was
    analysed, 2 when none was (one line on stderr)."""
    err = stream or sys.stderr
    wall0 = time.perf_counter()
    if strain_map is not None:
        from ..storage.strain_map import read_strain_map
        read_strain_map(strain_map)         # a bad file is one line before anything is written
    report = analyze(directory, out, fig4=fig4, delay_source=delay_source or "fam", stream=err,
                     strain_map=strain_map)
    if report.n_valid == 0:
        what = f" ({len(report.skipped)} broken file(s) skipped)" if report.skipped else ""
        print(f"bullet-therapy analyze: no valid session file under {directory}{what}", file=err)
        return EXIT_USAGE
    tasks = ",".join(r["task"] for r in report.table) or "none"
    apart = f" and {len(report.recovery)} patient trial(s)" if report.patients else ""
    apart += f" ({len(report.incomplete)} incomplete kept out of Table I)" if report.incomplete else ""
    print(f"{report.out}: {len(report.trials)} trial(s) of task(s) {tasks}{apart} from {report.n_valid} valid "
          f"session file(s) ({len(report.skipped)} broken skipped) in {time.perf_counter() - wall0:.1f} s; "
          f"see {report.out / 'report.md'}")
    return EXIT_OK
