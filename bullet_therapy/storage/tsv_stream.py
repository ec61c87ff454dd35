"""A table of numbers in a TSV file, streamed into one preallocated float64 array.

Reading the whole text and splitting it into Python lists of strings costs about ten times
the file's size (issue 21: 400 MB of TSV took 3.45 GB). `read_numeric_tsv` counts the lines
first (a pass over the bytes, in blocks), allocates the ``(n, width)`` array once, then reads
the file again in chunks of lines: each line is checked against the number syntax the export
writes (``repr`` of a float, or ``n/a``), and a checked chunk is converted by numpy's own
parser. The peak is the array plus one chunk of text.

The syntax is strict (what `bids_layout`'s number syntax accepts): ``1.5``, ``-2``, ``1e-3``, ``inf``,
``n/a`` (NaN); not ``nan``, ``0x10``, ``1_0``, spaces or other digits than ASCII. The first
bad line is refused naming the line and the column.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from ..tasks import check_small_file

__all__ = ["read_numeric_tsv", "CHUNK_LINES"]

#: Lines converted at once: a few MB of text at a time.
CHUNK_LINES = 1 << 15
_FIELD = rb"(?:[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?inf|n/a)"
_FIELD_RE = re.compile(_FIELD)
_BLOCK = 1 << 23


def _count_lines(f):
    """Lines from the current position to the end (a last line without its newline counts),
    as ``text.split("\\n")`` without a trailing empty piece would count them."""
    n, last = 0, b"\n"
    while True:
        block = f.read(_BLOCK)
        if not block:
            break
        n += block.count(b"\n")
        last = block[-1:]
    return n + (last != b"\n")


def _bad_line(path, error, line_no, raw, names, hint):
    """The refusal of a line that is not ``width`` numbers: its field count, else its first
    bad field."""
    text = raw.rstrip(b"\r")
    fields = text.split(b"\t")
    if len(fields) != len(names):
        raise error(f"{path}: line {line_no}: {len(fields)} fields, expected {len(names)}{hint}")
    for name, x in zip(names, fields):
        if not _FIELD_RE.fullmatch(x):
            shown = x[:40].decode("utf-8", errors="replace")
            raise error(f"{path}: line {line_no} column {name}: expected a number or n/a, got {shown!r}")
    raise error(f"{path}: line {line_no}: not a line of tab-separated numbers")


def read_numeric_tsv(path, what, error, limit, header=True, names=None, hint="", progress_bytes=None,
                     progress_label=None, count=True, progress=None):
    """``(header fields or None, array (n, width) float64)`` of a TSV of numbers.

    ``header``: the first line names the columns (then ``names`` defaults to it); without one
    ``names`` gives the columns. ``error``: the exception raised, one line ``"<file>: <field>:
    <what>"``; a file over ``limit`` bytes, or not a regular file, is refused before it is read.
    ``hint`` is added to a wrong field count. A file of ``progress_bytes`` or more shows a
    progress bar while it is read: ``progress(progress_label, megabytes, " MB")`` makes it (e.g.
    `commands.progress.ProgressBar`), with ``update(done)`` and ``close()``; None: none.
    ``count=False``: the header alone, ``(header, None)``.
    """
    path = Path(path)
    size = check_small_file(path, limit, what, error)
    try:
        f = open(path, "rb")
    except OSError as e:
        raise error(f"{path}: cannot read the {what} ({e.strerror or e})") from None
    with f:
        head, line0 = None, 1
        if header:
            first = f.readline()
            if not first:
                raise error(f"{path}: (header): missing: the file is empty")
            try:
                head = first.decode("utf-8").rstrip("\n").rstrip("\r").split("\t")
            except UnicodeDecodeError as e:
                raise error(f"{path}: (header): not UTF-8 text (byte {e.start}: {e.reason})") from None
            line0 = 2
        if not count:
            return head, None
        names = list(head if names is None else names)
        start = f.tell()
        n = _count_lines(f)
        f.seek(start)
        width = len(names)
        out = np.empty((n, width))
        if n == 0:
            return head, out
        line_re = re.compile(_FIELD + (rb"(?:\t" + _FIELD + rb"){%d}" % (width - 1)) + rb"\r?")
        bar = None
        if progress is not None and progress_bytes is not None and size >= progress_bytes:
            bar = progress(progress_label or f"reading {path.name}", size / 1e6, " MB")
        done_bytes, row, chunk = start, 0, []
        try:
            for raw in f:
                done_bytes += len(raw)
                line = raw[:-1] if raw.endswith(b"\n") else raw
                if line_re.fullmatch(line) is None:
                    _bad_line(path, error, row + len(chunk) + line0, line, names, hint)
                chunk.append(line)
                if len(chunk) == CHUNK_LINES:
                    row = _convert(chunk, out, row, path, error)
                    chunk = []
                    if bar is not None:
                        bar.update(done_bytes / 1e6)
            if chunk:
                row = _convert(chunk, out, row, path, error)
        finally:
            if bar is not None:
                bar.update(done_bytes / 1e6)
                bar.close()
        if row != n:
            raise error(f"{path}: {what} changed while it was read ({row:,} lines, then {n:,})")
        return head, out


def _convert(chunk, out, row, path, error):
    """Lines already checked, as rows ``row..`` of ``out``; returns the next row."""
    k = len(chunk)
    if row + k > len(out):
        raise error(f"{path}: the file grew while it was read")
    text = b"\n".join(chunk).replace(b"n/a", b"nan")
    out[row:row + k] = np.loadtxt(io.BytesIO(text), delimiter="\t", comments=None, ndmin=2,
                                  dtype=np.float64).reshape(k, out.shape[1])
    return row + k
