"""Deterministic inverse kinematics kept on disk between processes.

Two answers cost most of a trial's start-up (about 1 s of numpy IK): the start pose's IK
restarts (`reachability.ik_restarts`) and the joint path a task's path is followed along
(`reachability.check_path`). Both are pure functions of their arguments and of the code and
model that compute them, and every trial, every ``--jobs`` worker and every repetition of a
study asks them again. This module keeps them in files.

**The key** is a SHA-256 of every argument, each float by its exact bits (so that any
change to the robot's placement, the brace's mounting, the arm's length, the GH centre, the
task's path or its limits, the side, a seed or a tolerance gives another key), and of a
fingerprint of what computes the answer: the source of ``iiwa.py`` (the robot's model and
its IK), ``reachability.py`` (the restarts, the path following), ``shoulder.py`` (the
shoulder-to-flange mapping) and this file, numpy's version and the machine's architecture.
A changed line of any of them gives new keys: an answer is never read for a question it
was not computed for.

**The value** is the computed float64 arrays, written and read exactly (``.npy`` in an
``.npz``), so that a trial run from the cache is bit for bit the trial run without it (a
test checks this).

**Where**: ``$BULLET_THERAPY_CACHE`` (a folder; ``off`` turns the cache off), else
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
SOURCES = ("iiwa.py", "reachability.py", "shoulder.py", "ik_cache.py")

#: Per-process counts, for the tests and the benchmarks: {kind: [hits, misses]} (a hit in
#: this process's memory or on disk; a miss was computed).
COUNTS: dict = {}
#: This process's own answers (a study's trials ask the same questions again): name -> arrays.
_MEMORY: dict = {}
_MEMORY_MAX = 64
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
    return (Path(__file__).resolve().parent / name).read_bytes()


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


def _canon(v, h):
    """Feed ``v`` to hash ``h`` unambiguously: type tags, exact float bits, array shapes."""
    if v is None:
        h.update(b"N")
    elif isinstance(v, (bool, np.bool_)):
        h.update(b"b1" if v else b"b0")
    elif isinstance(v, (int, np.integer)):
        h.update(b"i" + str(int(v)).encode() + b";")
    elif isinstance(v, (float, np.floating)):
        h.update(b"f" + float(v).hex().encode() + b";")
    elif isinstance(v, str):
        b = v.encode()
        h.update(b"s" + str(len(b)).encode() + b":" + b)
    elif isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v, dtype=float)
        h.update(b"a" + repr(a.shape).encode() + a.tobytes())
    elif isinstance(v, (tuple, list)):
        h.update(b"(" + str(len(v)).encode() + b":")
        for x in v:
            _canon(x, h)
        h.update(b")")
    elif isinstance(v, dict):
        h.update(b"{" + str(len(v)).encode() + b":")
        for k in sorted(v):
            _canon(str(k), h)
            _canon(v[k], h)
        h.update(b"}")
    else:
        raise TypeError(f"ik_cache: cannot key a {type(v).__name__}")


def key(kind, fields):
    """The entry name for ``kind`` and its arguments ``fields`` (a dict)."""
    h = hashlib.sha256()
    _canon(kind, h)
    _canon(fields, h)
    _canon(fingerprint(), h)
    return f"{kind}-{h.hexdigest()[:40]}"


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


def clear_memory():
    """Forget this process's answers (the disk entries stay): the next question reads the
    disk or computes."""
    _MEMORY.clear()


def cached(kind, fields, compute):
    """The arrays ``compute()`` returns (a dict of name -> ndarray), from this process's
    memory or the cache folder when an entry for ``kind`` and ``fields`` exists, else
    computed and stored. The caller gets its own copies. An exception from ``compute``
    passes through and nothing is stored."""
    counts = COUNTS.setdefault(kind, [0, 0])
    name = key(kind, fields)
    found = _MEMORY.get(name)
    directory = cache_dir()
    if found is None and directory is not None:
        found = _read(directory / f"{name}.npz")
    if found is not None:
        counts[0] += 1
    else:
        counts[1] += 1
        found = {k: np.array(v) for k, v in compute().items()}
        if directory is not None:
            _write(directory, name, found)
    if len(_MEMORY) >= _MEMORY_MAX:
        _MEMORY.clear()
    _MEMORY[name] = found
    return {k: v.copy() for k, v in found.items()}
