"""How the analysis writes its files: atomically (a reader never sees half a table), numbers
in CSV cells and Markdown tables."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..storage.atomic import write_atomic

__all__ = ["write_bytes", "fmt", "write_csv", "md_table"]


def write_bytes(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, data)


def fmt(x, digits=6):
    if isinstance(x, str):
        return x
    if x is None:
        return ""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    x = float(x)
    return "" if not math.isfinite(x) else f"{x:.{digits}g}"


def write_csv(path, columns, rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([fmt(r[c]) for c in columns])
    return write_bytes(path, buf.getvalue().encode("utf-8"))


def md_table(columns, rows, digits=3):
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
