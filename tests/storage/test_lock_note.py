"""A study folder's lock left by a process that is gone is taken over; the library says so in
the lock's ``note`` and writes it only where its caller asks (only the commands print)."""

import io
import json
import socket
import subprocess
import sys

from bullet_therapy.storage.study_lock import LOCK_NAME, acquire


def _gone_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _stale_lock(root):
    root.mkdir(parents=True, exist_ok=True)
    pid = _gone_pid()
    (root / LOCK_NAME).write_text(json.dumps({"pid": pid, "host": socket.gethostname(),
                                              "since": "2026-01-01T00:00:00+00:00", "by": "study"}) + "\n")
    return pid


def test_the_takeover_is_a_note_and_reaches_only_the_stream_given(tmp_path, capsys):
    root = tmp_path / "study"
    pid = _stale_lock(root)
    lock = acquire(root, "trial 01")
    try:
        assert f"took over the study folder's lock from PID {pid} on {socket.gethostname()}" in lock.note
        assert "gone" in lock.note and "\n" not in lock.note
    finally:
        lock.release()
    assert capsys.readouterr() == ("", "")                  # nothing printed by the library
    pid = _stale_lock(root)
    stream = io.StringIO()
    lock = acquire(root, "study", stream=stream)
    lock.release()
    assert stream.getvalue() == lock.note + "\n" and f"PID {pid}" in lock.note
    assert capsys.readouterr() == ("", "")


def test_a_lock_released_cleanly_is_taken_without_a_note(tmp_path):
    root = tmp_path / "study"
    root.mkdir()
    acquire(root, "study").release()
    stream = io.StringIO()
    lock = acquire(root, "study", stream=stream)
    lock.release()
    assert lock.note == "" and stream.getvalue() == ""
