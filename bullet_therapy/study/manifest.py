"""A study's record on disk: the plan (``study.json``, written once) and the log (``study.jsonl``,
one line appended per finished trial).

``study.json`` holds what the study is: its options, the population, the seeds, the simulated
participants and patients, the task definitions' hashes. It is written when the study is
created and again only when a resume makes the plan larger (more participants, patients or
repetitions) or ``--redo`` starts it afresh; never once per trial. ``study.jsonl`` gets one
JSON line per finished trial (and one per invocation of the command), appended and fsynced,
so a study of 16,000 trials writes 16,000 short lines instead of rewriting a growing manifest
after each.

Reading a study (`read_manifest`, also `read_study`) = the plan plus the log replayed in
order: a later line for a file replaces an earlier one; a line that does not parse (a write
cut short by a crash) is ignored. The result has the shape the single manifest had before:
``trials`` maps each file (relative to the folder, POSIX) to its entry, ``invocations`` lists
the commands run.

A study made by the previous version (schema ``bullet_therapy.study/1``: one ``study.json``
holding ``trials``) is still read the same way; the first resume converts it (its trials
become lines of ``study.jsonl``, the old file is kept as ``study.json.v1``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from datetime import datetime, timezone
from pathlib import Path

from ..storage.atomic import write_atomic
from ..storage.session_file import SessionFileError

__all__ = ["MANIFEST_NAME", "LOG_NAME", "MANIFEST_SCHEMA", "OLD_SCHEMA", "read_manifest", "read_study",
           "read_plan", "write_plan", "StudyLog", "set_aside", "sha256_of", "now", "finite_or_none",
           "convert_old"]

MANIFEST_NAME = "study.json"
LOG_NAME = "study.jsonl"
MANIFEST_SCHEMA = "bullet_therapy.study/2"
OLD_SCHEMA = "bullet_therapy.study/1"


def now():
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def finite_or_none(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def set_aside(path, suffix="broken"):
    """Rename ``path`` to ``<name>.<suffix>`` (or ``.<suffix>-2``, ...), never over another
    file, never deleting; returns the new path."""
    path = Path(path)
    for k in range(1, 10000):
        target = path.with_name(f"{path.name}.{suffix}" + ("" if k == 1 else f"-{k}"))
        if not target.exists() and not target.is_symlink():
            os.rename(path, target)
            return target
    raise OSError(f"{path}: no free name to set it aside")


def read_plan(out_dir):
    """``study.json`` of ``out_dir`` as a dict (either schema), or None if there is none.
    Raises SessionFileError (bad input) if it is not a study manifest."""
    path = Path(out_dir) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SessionFileError(path, None, f"unreadable study manifest ({e}); move it away to start afresh") from None
    if not isinstance(data, dict) or data.get("schema") not in (MANIFEST_SCHEMA, OLD_SCHEMA):
        raise SessionFileError(path, "schema", f"not a {MANIFEST_SCHEMA} manifest")
    if data["schema"] == OLD_SCHEMA and not isinstance(data.get("trials", {}), dict):
        raise SessionFileError(path, "trials", "expected an object (file -> entry)")
    return data


def _replay(path):
    """``(trials, invocations)`` from ``study.jsonl``: later lines win, unparsable lines
    (cut short by a crash) are skipped."""
    trials, invocations = {}, []
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        return trials, invocations
    except OSError as e:
        raise SessionFileError(path, None, f"unreadable study log ({e.strerror or e})") from None
    with f:
        for raw in f:
            try:
                line = json.loads(raw.decode("utf-8"))
            except (ValueError, UnicodeDecodeError):
                continue
            if not isinstance(line, dict):
                continue
            if isinstance(line.get("file"), str):
                trials[line["file"]] = line
            elif isinstance(line.get("invocation"), dict):
                invocations.append(line["invocation"])
    return trials, invocations


def read_manifest(out_dir):
    """The study of ``out_dir`` as one dict (the plan, with ``trials`` and ``invocations``
    replayed from ``study.jsonl``), or None if there is none. Raises SessionFileError (bad
    input) if ``study.json`` exists but is not a study manifest."""
    plan = read_plan(out_dir)
    if plan is None:
        return None
    trials, invocations = _replay(Path(out_dir) / LOG_NAME)
    if plan["schema"] == OLD_SCHEMA:
        trials = {**plan.get("trials", {}), **trials}
        invocations = list(plan.get("invocations", [])) + invocations
    return {**plan, "trials": trials, "invocations": invocations}


#: The merged view of a study, for readers (analysis): the same as `read_manifest`.
read_study = read_manifest


def write_plan(out_dir, plan):
    """Write ``study.json`` (the plan, no trials) so that it is the old one or the whole new
    one."""
    plan = {k: v for k, v in plan.items() if k not in ("trials", "invocations")}
    write_atomic(Path(out_dir) / MANIFEST_NAME, json.dumps(plan, indent=1, allow_nan=False) + "\n")


class StudyLog:
    """``study.jsonl``, opened for appending by the study folder's one writer."""

    def __init__(self, out_dir):
        self.path = Path(out_dir) / LOG_NAME
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_BINARY", 0), 0o666)
        # a last line cut short by a crash is ended, so the next line starts on its own
        size = os.fstat(self._fd).st_size
        if size:
            with open(self.path, "rb") as f:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    self._write(b"\n")

    def _write(self, data):
        while data:
            data = data[os.write(self._fd, data):]

    def append(self, entry):
        """One line, on the disk before this returns."""
        self._write((json.dumps(entry, allow_nan=False, ensure_ascii=False) + "\n").encode("utf-8"))
        os.fsync(self._fd)

    def invocation(self, command, version):
        self.append({"invocation": {"at": now(), "command": command, "version": version}})

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def convert_old(out_dir, manifest, log):
    """A ``/1`` manifest's trials become lines of ``log``; the old file is kept as
    ``study.json.v1``. Returns the new name."""
    for entry in manifest.get("trials", {}).values():
        if isinstance(entry, dict) and isinstance(entry.get("file"), str):
            log.append(entry)
    for inv in manifest.get("invocations", []):
        if isinstance(inv, dict):
            log.append({"invocation": inv})
    return set_aside(Path(out_dir) / MANIFEST_NAME, "v1")
