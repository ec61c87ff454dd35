"""Deterministic inverse kinematics kept on disk between processes (the shell's store).

Two answers cost most of a trial's start-up (about 1 s of numpy IK): the start pose's IK
restarts (`reachability.ik_restarts`) and the joint path a task's path is followed along
(`reachability.check_path`). Both are pure functions of their arguments and of the code and
model that compute them, and every trial, every ``--jobs`` worker and every repetition of a
study asks them again. The core remembers them within a process (`reachability.remembered`,
keyed by every argument's exact bits); `DISK` keeps them in files for the next process.

**The key** is the core's (`reachability.answer_key`: a SHA-256 of the kind of answer and of
every argument, each float by its exact bits, so that any change to the robot's placement,
the brace's mounting, the arm's length, the GH centre, the task's path or its limits, the
side, a seed or a tolerance gives another key) hashed again with a fingerprint of what
computes the answer: the source of ``iiwa.py`` (the robot's model and its IK),
``reachability.py`` (the restarts, the path following), ``shoulder.py`` (the
shoulder-to-flange mapping) and this file, numpy's version and the machine's architecture.
A changed line of any of them gives new file names: an answer is never read for a question
it was not computed for.

**The value** is the computed float64 arrays, written and read exactly (``.npy`` in an
``.npz``), so that a trial run from the cache is bit for bit the trial run without it (a
test checks this).

**Where**: ``$BULLET_THERAPY_CACHE`` (a folder; ``off`` turns the disk off), else
``$XDG_CACHE_HOME/bullet_therapy``, else ``~/.cache/bullet_therapy``. Caching only saves
time: an entry that is missing, unreadable or corrupt is computed again (and rewritten), and
a folder that cannot be written is not used, silently. Entries are small (a few kB); nothing
removes old ones (``rm -r`` the folder is always safe).
"""

from __future__ import annotations

import hashlib
import io
import os
import platform
import zipfile
from pathlib import Path

import numpy as np

ENV = "BULLET_THERAPY_CACHE"
#: Files whose source decides the cached answers (see the module docstring).
SOURCES = ("iiwa.py", "reachability.py", "shoulder.py", "sim/ik_cache.py")

_FINGERPRINT = None


def cache_dir():
    """The cache folder (a Path), or None when ``$BULLET_THERAPY_CACHE`` is ``off``."""
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("off", "0", "none", "no"):
        return None
    if v:
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bullet_therapy"


def _source(name):
    """A source file's bytes, by its path below the package (``sim/ik_cache.py``)."""
    return (Path(__file__).resolve().parents[1] / name).read_bytes()


def fingerprint():
    """SHA-256 (hex) of the code and model the cached answers come from."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        h = hashlib.sha256()
        for name in SOURCES:
            h.update(name.encode())
            h.update(_source(name))
        h.update(f"numpy {np.__version__} {platform.machine()}".encode())
        _FINGERPRINT = h.hexdigest()
    return _FINGERPRINT


def _read(path):
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _write(directory, name, arrays):
    try:
        directory.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        tmp = directory / f".{name}.{os.getpid()}.tmp"
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, directory / f"{name}.npz")   # whole or not at all, even with two writers
    except OSError:
        pass


class DiskStore:
    """The cache folder as the core's store (`reachability.remembered`): ``load`` an answer
    or None, ``save`` one; the folder is looked up at every call (the environment decides)."""

    def _path(self, kind, key):
        directory = cache_dir()
        if directory is None:
            return None
        name = hashlib.sha256(f"{key} {fingerprint()}".encode()).hexdigest()[:40]
        return directory / f"{kind}-{name}.npz"

    def load(self, kind, key):
        path = self._path(kind, key)
        return None if path is None else _read(path)

    def save(self, kind, key, arrays):
        path = self._path(kind, key)
        if path is not None:
            _write(path.parent, path.stem, arrays)


#: The store the world uses.
DISK = DiskStore()
