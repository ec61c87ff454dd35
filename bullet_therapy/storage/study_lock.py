"""One writer per study folder: the lock on ``DIR/.lock`` (DESIGN.md section 7).

A folder is a *study folder* when it or its parent holds ``study.json``; its lock is that
root's ``.lock``. Whoever writes into a study folder holds it: the study for its whole run,
a ``trial --out`` into it, the GUI protocol, ``recover``. The study's own workers write under
the study's lock and take none (`under_lock`).

- `fcntl.lockf` (``msvcrt.locking`` on Windows) on ``DIR/.lock``, which is never deleted. A
  record lock dies with its process, so a ``kill -9`` frees it; the file's content (PID, host,
  start time, who) then names a process that is gone. On a clean release the content becomes
  ``released``.
- A second writer is refused at once (`LockHeld`, a UsageError: one line naming the holder,
  exit 2). A free lock whose content names a process that is gone is taken over, said in one
  line.
- POSIX record locks belong to the process, and closing *any* descriptor of the file drops
  them: within one process the lock is therefore shared (a count), and the file is opened
  once per holding, never again while held.
- On a network file system (NFS, SMB/CIFS, sshfs, 9p, ...) record locks are unreliable: such a
  folder is refused (`NetworkFolder`).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
from datetime import datetime, timezone
from pathlib import Path

from ..errors import UsageError

__all__ = ["LOCK_NAME", "STUDY_PLAN", "RELEASED", "LockHeld", "NetworkFolder", "StudyLock", "study_root",
           "acquire", "acquire_for", "under_lock", "holder_alive", "filesystem_type", "check_local",
           "NETWORK_FILESYSTEMS"]

LOCK_NAME = ".lock"
#: The file that makes a folder a study folder (`study_manifest.MANIFEST_NAME`).
STUDY_PLAN = "study.json"
RELEASED = "released"
#: File system types (/proc/mounts) whose record locks cannot be trusted.
NETWORK_FILESYSTEMS = ("nfs", "nfs4", "cifs", "smb", "smb2", "smb3", "smbfs", "fuse.sshfs", "sshfs", "9p",
                       "afs", "ceph", "fuse.ceph", "glusterfs", "fuse.glusterfs", "lustre", "gpfs", "davfs",
                       "fuse.davfs2", "fuse.s3fs", "fuse.rclone", "virtiofs", "vboxsf", "ncpfs", "coda")


class LockHeld(UsageError):
    """Another live process writes into the study folder (one line naming it)."""


class NetworkFolder(UsageError):
    """The study folder is on a network file system, where locks are unreliable."""


def study_root(path):
    """The study folder ``path`` belongs to: ``path`` itself or its parent when it holds
    ``study.json``; else None."""
    path = Path(path)
    for p in (path, path.parent):
        if (p / STUDY_PLAN).is_file():
            return p
    return None


def filesystem_type(path, mounts=None):
    """The file system type of ``path`` from ``/proc/mounts`` (or ``mounts``, its text), the
    longest mount point that contains it; None where there is no such table."""
    if mounts is None:
        try:
            with open("/proc/mounts", encoding="utf-8", errors="replace") as f:
                mounts = f.read()
        except OSError:
            return None
    target = os.path.realpath(path)
    best, kind = "", None
    for line in mounts.splitlines():
        fields = line.split()
        if len(fields) < 3:
            continue
        point = fields[1].replace("\\040", " ")
        inside = target == point or target.startswith(point.rstrip("/") + "/")
        if inside and len(point) >= len(best):
            best, kind = point, fields[2]
    return kind


def check_local(root, mounts=None):
    """Refuse (`NetworkFolder`) a folder on a network file system (``mounts``: the text of a
    mount table, for a test; default /proc/mounts)."""
    kind = filesystem_type(root, mounts)
    if kind is not None and (kind in NETWORK_FILESYSTEMS or kind.startswith(("nfs", "smb", "fuse.sshfs"))):
        raise NetworkFolder(f"{root}: is on a network file system ({kind}), where file locks are unreliable "
                            "and two writers could corrupt the study; use a local folder")


def holder_alive(info):
    """Whether the holder a lock file names may still run: a process of this host that exists
    (another host's cannot be checked: assumed alive)."""
    if not isinstance(info, dict) or not isinstance(info.get("pid"), int):
        return False
    if info.get("host") != socket.gethostname():
        return True
    try:
        os.kill(info["pid"], 0)
    except ProcessLookupError:
        return False
    except OSError:            # it exists, owned by someone else
        return True
    return True


def _parse(text):
    text = text.strip()
    if not text or text == RELEASED:
        return None
    try:
        info = json.loads(text)
    except ValueError:
        return {"raw": text[:80]}
    return info if isinstance(info, dict) else {"raw": text[:80]}


def _describe(info):
    if not info:
        return "another process (its lock file names none)"
    if "raw" in info:
        return f"another process ({info['raw']!r})"
    what = f" ({info['by']})" if info.get("by") else ""
    return f"PID {info.get('pid')} on {info.get('host')} since {info.get('since')}{what}"


if sys.platform == "win32":  # pragma: no cover - written for Windows, not testable here
    import msvcrt

    def _try_lock(fd):
        os.lseek(fd, 0, os.SEEK_SET)
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False

    def _unlock(fd):
        os.lseek(fd, 0, os.SEEK_SET)
        try:
            msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
        except OSError:
            pass
else:
    import fcntl

    def _try_lock(fd):
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:         # EAGAIN / EACCES: held by another process
            return False

    def _unlock(fd):
        fcntl.lockf(fd, fcntl.LOCK_UN)


def _read_fd(fd):
    """The lock file's text ("" where it cannot be read: a region Windows keeps locked)."""
    try:
        return _read_all(fd)
    except OSError:
        return ""


def _read_all(fd):
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while True:
        b = os.read(fd, 4096)
        if not b:
            break
        chunks.append(b)
        if sum(map(len, chunks)) > 65536:
            break
    return b"".join(chunks).decode("utf-8", errors="replace")


def _write_fd(fd, text):
    os.lseek(fd, 0, os.SEEK_SET)
    os.ftruncate(fd, 0)
    data = text.encode("utf-8")
    while data:
        data = data[os.write(fd, data):]
    os.fsync(fd)


class StudyLock:
    """A holding of a study folder's lock; `release` (or a ``with`` block) gives it back."""

    def __init__(self, root, shared, note=""):
        self.root = Path(root)
        self._shared = shared
        self.note = note            # "taken over from ..." when the last holder was gone
        self.released = False

    @property
    def info(self):
        return None if self._shared is None else self._shared["info"]

    def release(self):
        if self.released:
            return
        self.released = True
        if self._shared is not None:
            _drop(self._shared)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


_HELD = {}                  # realpath of the root -> {"fd", "count", "info", "restore"}
_COVERED = {}               # realpath of the root -> the holder a worker writes under
_GUARD = threading.Lock()


def _drop(shared):
    with _GUARD:
        shared["count"] -= 1
        if shared["count"] > 0:
            return
        _HELD.pop(shared["key"], None)
        fd = shared["fd"]
        try:
            _write_fd(fd, shared["restore"] if shared["restore"] is not None else RELEASED + "\n")
        except OSError:
            pass
        try:
            _unlock(fd)
        finally:
            os.close(fd)


def acquire(root, by, keep_content=False, stream=None):
    """Hold the lock of the study folder ``root`` for ``by`` (e.g. ``"study"``); returns a
    `StudyLock`. Refused (`LockHeld`) when another live process holds it; a free lock whose
    content names a process that is gone is taken over, said in one line in the lock's
    ``note`` (and written to ``stream`` when the caller gives one). ``keep_content``: on
    release put back what the file said before (``recover``, a short maintenance step,
    leaves the last writer's trace as it found it)."""
    root = Path(root)
    key = os.path.realpath(root)
    with _GUARD:
        if key in _COVERED:
            return StudyLock(root, None)
        shared = _HELD.get(key)
        if shared is not None:
            shared["count"] += 1
            return StudyLock(root, shared)
    check_local(root)
    path = root / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_BINARY", 0), 0o666)
    except OSError as e:
        raise UsageError(f"{path}: cannot open the study folder's lock ({e.strerror or e})") from None
    try:
        if not _try_lock(fd):
            info = _parse(_read_fd(fd))
            raise LockHeld(f"{root}: the study folder is in use by {_describe(info)}; one writer at a "
                           "time: wait for it to end, or use another folder")
        before = _read_fd(fd)
        old = _parse(before)
        note = ""
        if old is not None and old.get("pid") != os.getpid() and not holder_alive(old):
            note = f"{root}: took over the study folder's lock from {_describe(old)}, a process that is gone"
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "since": datetime.now(timezone.utc).isoformat(timespec="seconds"), "by": str(by)}
        _write_fd(fd, json.dumps(info) + "\n")
    except BaseException:
        os.close(fd)
        raise
    if note and not keep_content and stream is not None:
        stream.write(note + "\n")
    shared = {"key": key, "fd": fd, "count": 1, "info": info, "restore": before if keep_content else None}
    with _GUARD:
        _HELD[key] = shared
    return StudyLock(root, shared, note)


def acquire_for(out, by, stream=None):
    """The lock for writing into ``out`` when it is (in) a study folder (`study_root`), else
    None."""
    root = study_root(out)
    return None if root is None else acquire(root, by, stream=stream)


class under_lock:
    """In a study's worker process: ``root`` is written under the study's lock (``holder``,
    its content), so the trials here take none."""

    def __init__(self, root, holder=None):
        self.key = os.path.realpath(root)
        self.holder = holder

    def __enter__(self):
        with _GUARD:
            _COVERED[self.key] = self.holder
        return self

    def __exit__(self, *exc):
        with _GUARD:
            _COVERED.pop(self.key, None)
