"""Crash-safe trial data: an append-only journal of a running trial, and its recovery.

A running trial appends its new samples, beep onsets and events to
``sub-<id>_task-<label>_run-<k>.journal`` beside where its session file will go, at least
every second of session time, with unbuffered writes (a SIGKILL loses at most the last
second; the operating system keeps what was written). Appending costs O(new samples): a
two-hour trial never rewrites what it already wrote. The journal's name also reserves the run
number. When the trial ends normally the session file replaces the journal; after a crash,
`recover` assembles the journal into the trial's session file (metadata ``recovered: true``,
event ``recovered``).

A journal's writer holds a record lock on it while it writes (`journal_in_use`), so that no
one sets aside a live journal. A journal is unlinked only by its writer, and only while its
path still names the file the writer has open (`Journal.close`), or by `recover` once the
session file it made reads back. In a study folder `recover` holds the folder's lock
(`bullet_therapy.storage.study_lock`).

Format (little-endian): the magic ``b"BTJ1"``, then chunks ``kind (1 byte) | length (u32) |
payload``: kind ``H`` a JSON header (metadata and the task), ``S`` samples (float64 rows of
`trials.loop.SAMPLE_COLUMNS`), ``O`` beep onsets (float64), ``E`` events (JSON list). A chunk cut
short by a crash is ignored.
"""

from __future__ import annotations

import json
import os
import struct
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import BadInput, NotSaved
from ..storage.session_file import (SessionExistsError, SessionFileError, parse_session_name, read_session,
                           session_path, write_session)

MAGIC = b"BTJ1"
SUFFIX = ".journal"
#: The largest journal read back (a 4 h trial journals about 140 MB).
MAX_JOURNAL_BYTES = 512 * 2 ** 20
_CHUNK = struct.Struct("<cI")


class JournalError(BadInput):
    """A journal that cannot be recovered; the message names the file."""


class Journal:
    """The append-only journal of one running trial. Build it with `Journal.create`."""

    def __init__(self, path, fd, run, n_columns):
        self.path = Path(path)
        self.run = run
        self._fd = fd
        self._n_columns = n_columns
        self._last_sync = time.monotonic()

    @classmethod
    def create(cls, out_dir, participant, task_label, header, n_columns, run=None):
        """Open a new journal under the next free run (or ``run`` if free), reserving it."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        for _ in range(1000):
            path = session_path(out_dir, participant, task_label, run).with_suffix(SUFFIX)
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
            except FileExistsError:
                run = None        # taken: the next free one
                continue
            k = parse_session_name(path.name)[2]
            _lock_quietly(fd)
            j = cls(path, fd, k, n_columns)
            j._write(MAGIC)
            j._chunk(b"H", json.dumps({**header, "run": k}, ensure_ascii=False).encode("utf-8"))
            return j
        raise JournalError(f"{out_dir}: no free run number for a journal")

    def _write(self, data):
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _chunk(self, kind, payload):
        self._write(_CHUNK.pack(kind, len(payload)) + payload)

    def append(self, samples, onsets=(), events=()):
        """Append rows of samples (n, n_columns), new onsets and new events; flushed to the
        operating system at once, and to the disk at most once a wall-clock second."""
        samples = np.ascontiguousarray(samples, dtype="<f8")
        if samples.size:
            if samples.ndim != 2 or samples.shape[1] != self._n_columns:
                raise ValueError(f"journal: expected rows of {self._n_columns} values, got {samples.shape}")
            self._chunk(b"S", samples.tobytes())
        if len(onsets):
            self._chunk(b"O", np.asarray(onsets, dtype="<f8").tobytes())
        if len(events):
            self._chunk(b"E", json.dumps(list(events), ensure_ascii=False).encode("utf-8"))
        now = time.monotonic()
        if now - self._last_sync >= 1.0:
            os.fsync(self._fd)
            self._last_sync = now

    @property
    def closed(self):
        return self._fd is None

    def close(self, remove=False):
        """Close the journal; with ``remove``, unlink it, but only if its path still names the
        file written here (a path renamed meanwhile may name another writer's journal)."""
        if self._fd is None:
            return
        try:
            if remove and _same_file(self._fd, self.path):
                self.path.unlink()
        finally:
            os.close(self._fd)
            self._fd = None


def _same_file(fd, path):
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


if sys.platform == "win32":  # pragma: no cover - no record locks on a journal there
    def _lock_quietly(fd):
        pass

    def journal_in_use(path):
        return False
else:
    import fcntl

    def _lock_quietly(fd):
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            pass

    def journal_in_use(path):
        """Whether a live process writes ``path`` (it holds the journal's record lock). Not for
        a journal this very process writes: closing the probe would drop that lock."""
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError:
            return False
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        finally:
            os.close(fd)
        return False


def read_journal(path):
    """``(header, samples (N, n_columns), onsets, events)`` of a journal; a chunk cut short
    at the end (a crash while writing) is dropped. Raises JournalError for a file that is not
    a journal."""
    path = Path(path)
    from ..tasks import read_small_bytes

    data = read_small_bytes(path, MAX_JOURNAL_BYTES, "journal", JournalError)
    if not data.startswith(MAGIC):
        raise JournalError(f"{path}: not a bullet_therapy journal")
    pos, header, blocks, onsets, events = len(MAGIC), None, [], [], []
    while pos + _CHUNK.size <= len(data):
        kind, n = _CHUNK.unpack_from(data, pos)
        payload = data[pos + _CHUNK.size: pos + _CHUNK.size + n]
        if len(payload) < n:
            break
        pos += _CHUNK.size + n
        try:
            if kind == b"H":
                header = json.loads(payload.decode("utf-8"))
            elif kind == b"S":
                blocks.append(np.frombuffer(payload, dtype="<f8"))
            elif kind == b"O":
                onsets.extend(np.frombuffer(payload, dtype="<f8").tolist())
            elif kind == b"E":
                events.extend(json.loads(payload.decode("utf-8")))
            else:
                raise ValueError(f"unknown chunk {kind!r}")
        except (ValueError, UnicodeDecodeError, RecursionError) as e:
            raise JournalError(f"{path}: damaged chunk at byte {pos}: {type(e).__name__}") from None
    if header is None:
        raise JournalError(f"{path}: the journal has no header (it was cut short at its start)")
    try:
        n_cols = int(header["n_columns"])
        if n_cols < 1:
            raise ValueError(f"n_columns {n_cols}")
    except (KeyError, TypeError, ValueError) as e:
        raise JournalError(f"{path}: damaged header ({type(e).__name__}: {e})") from None
    flat = np.concatenate(blocks) if blocks else np.zeros(0)
    samples = flat[: len(flat) // n_cols * n_cols].reshape(-1, n_cols)
    return header, samples, onsets, events


def recover(path, out=None):
    """Assemble a trial cut short into its session file; returns the session file's path.

    The session file takes the journal's run number, beside the journal or in ``out``; the
    journal is removed only once the session file written beside it reads back (with ``out``
    it is left in place). A write that fails raises `NotSaved` (the journal is kept). A
    journal that a live process still writes is refused (`JournalError`) unless ``out`` is
    given (then it is only read).
    """
    from .loop import SAMPLE_COLUMNS, assemble_session
    from ..tasks import Task, TaskError

    path = Path(path)
    if out is None and journal_in_use(path):
        # (with ``out`` the journal is only read: a snapshot of a live trial, left in place)
        raise JournalError(f"{path}: a running trial still writes it; it is recovered only after a crash "
                           "(or copied now with --out DIR)")
    header, samples, onsets, events = read_journal(path)
    try:
        meta0, task_def, run = header["metadata"], header["task"], int(header["run"])
        n_cols = int(header["n_columns"])
        task = Task.from_dict(task_def, source=meta0.get("task_source", str(path)))
    except (KeyError, TypeError, ValueError, AttributeError, TaskError) as e:
        raise JournalError(f"{path}: damaged header ({type(e).__name__}: {e})") from None
    full = sum(SAMPLE_COLUMNS.values())
    if n_cols == full - 1 and samples.shape[1:] == (n_cols,):
        # a journal written before felt_intensity was logged: nobody felt anything
        samples = np.column_stack([samples, np.full(len(samples), np.nan)])
        n_cols = full
    if n_cols != full or samples.shape[1:] != (n_cols,):
        raise JournalError(f"{path}: header: n_columns {n_cols}, but a sample has "
                           f"{sum(SAMPLE_COLUMNS.values())} values")
    columns, col = {}, 0
    for key, n in SAMPLE_COLUMNS.items():
        block = samples[:, col:col + n]
        columns[key] = block[:, 0].copy() if n == 1 else block.copy()
        col += n
    t_end = float(columns["t"][-1]) if len(columns["t"]) else 0.0
    # A crash ended it: nobody chose to, and the loop never said the path was delivered.
    metadata = {**meta0, "run": run, "recovered": True, "ended_by": "fault", "completed": False,
                "events": list(events) + [{"t": t_end, "kind": "recovered",
                                           "detail": f"assembled from {path.name}"}]}
    try:
        arrays, metadata = assemble_session(task, metadata, columns, onsets)
    except (KeyError, TypeError, ValueError) as e:
        raise JournalError(f"{path}: cannot assemble its samples ({type(e).__name__}: {e})") from None
    target = (Path(out) if out is not None else path.parent) / path.with_suffix(".npz").name
    try:
        if out is not None:
            Path(out).mkdir(parents=True, exist_ok=True)
        write_session(target, arrays, metadata)
    except SessionExistsError:
        raise JournalError(f"{path}: {target} exists already; the journal was left as it is") from None
    except SessionFileError as e:
        raise JournalError(f"{path}: {e}") from None
    except OSError as e:
        raise NotSaved(f"bullet-therapy recover: could not write {target} ({e.strerror or e}); "
                       f"the journal {path} is kept") from None
    if out is None:
        try:
            read_session(target)
        except SessionFileError as e:
            raise JournalError(f"{path}: {target} does not read back ({e.reason}); the journal is kept") from None
        path.unlink()
    return target


def recover_journals(path, out=None):
    """``bullet-therapy recover PATH [--out DIR]``'s work: every journal at ``path`` (one
    journal, or a folder searched for them) assembled by `recover`, yielding ``(journal,
    session file, None)``, or ``(journal, None, error)`` for one that cannot be (a
    `JournalError`, or `NotSaved` when a write failed), as each is done; the others go on.
    Raises JournalError when there is no journal at all.

    In a study folder, nothing is unlinked while another live process writes there: the
    study's lock is held until the last journal is done (with ``out`` the journals are only
    read: the lock is the one of where the files go)."""
    from ..storage.study_lock import acquire, study_root

    path = Path(path)
    journals = sorted(path.rglob(f"*{SUFFIX}")) if path.is_dir() else [path]
    if not journals:
        raise JournalError(f"{path}: no journal (*{SUFFIX}) to recover")
    locks = {}
    try:
        for where in ([Path(out)] if out is not None else [j.parent for j in journals]):
            root = study_root(where)
            if root is not None and root not in locks:
                # the last writer's trace is put back: the next study says it took over
                locks[root] = acquire(root, "recover", keep_content=True)
        for j in journals:
            try:
                yield j, recover(j, out), None
            except (JournalError, NotSaved) as e:
                yield j, None, e
    finally:
        for lock in locks.values():
            lock.release()
