"""``bullet-therapy export FILE.npz --csv``: a session's samples as CSV, for R or a spreadsheet.

One row per sample, one column per quantity, SI units and degrees as in the session file
(DESIGN.md section 3)::

    t_s,alpha_hat_ar_deg,alpha_hat_pe_deg,alpha_hat_se_deg,alpha_true_ar_deg,...,intensity,reference_intensity
    0,0,0,90,...

A missing value (the input faulted, no reference in free mode) is an empty field, which
R's ``read.csv``, pandas and spreadsheets all read as missing. The file is written beside
the session as ``<stem>.csv``, atomically (complete or not at all).

>>> import tempfile, numpy as np
>>> from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session
>>> tmp = tempfile.TemporaryDirectory()
>>> a = empty_arrays(np.arange(-90, 91, 4.0), np.arange(-20, 161, 4.0), np.arange(0, 145, 4.0), n=2)
>>> a["t"] = np.array([0.0, 0.01]); a["intensity"] = np.array([0.0, 0.25])
>>> a["alpha_hat_deg"] = np.array([[0.0, 40.0, 90.0], [0.0, 40.5, 90.0]])
>>> path = write_session(f"{tmp.name}/sub-01_task-free_run-1.npz", a, example_metadata())
>>> csv_path = export_csv(path)
>>> print(csv_path.read_text().splitlines()[2])
0.01,0,40.5,90,,,,,,,0.25,
>>> tmp.cleanup()
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .session_file import read_session

__all__ = ["CSV_COLUMNS", "export_csv"]

CSV_COLUMNS = (
    "t_s",
    "alpha_hat_ar_deg", "alpha_hat_pe_deg", "alpha_hat_se_deg",
    "alpha_true_ar_deg", "alpha_true_pe_deg", "alpha_true_se_deg",
    "alpha_ref_ar_deg", "alpha_ref_pe_deg", "alpha_ref_se_deg",
    "intensity", "reference_intensity",
)


def _fmt(v):
    """Shortest text that reads back as the same float64 (``0.01``, ``90``); NaN is empty."""
    if v != v:
        return ""
    if math.isinf(v):
        return "Inf" if v > 0 else "-Inf"
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(float(v))


def export_csv(path, out=None):
    """Write the samples of the session file ``path`` as CSV (default ``<stem>.csv`` beside
    it); returns the path written. Raises SessionFileError for a broken session file."""
    s = read_session(path)
    target = Path(out) if out is not None else Path(path).with_suffix(".csv")
    cols = np.column_stack([s.t, s.alpha_hat_deg, s.alpha_true_deg, s.alpha_ref_deg,
                            s.intensity, s.reference_intensity]) if s.n_samples else np.zeros((0, len(CSV_COLUMNS)))
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    for row in cols.tolist():
        buf.write(",".join(_fmt(v) for v in row) + "\n")
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(target, buf.getvalue().encode("utf-8"))
    return target
