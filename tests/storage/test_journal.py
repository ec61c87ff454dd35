"""Crash-safe data: a real-time trial killed with SIGKILL is recovered from its journal."""

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.discomfort_map import DiscomfortMap
from bullet_therapy.trials.journal import JournalError, read_journal, recover
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.tasks import load_task

from cli_helpers import cli, spawn

pytestmark = [pytest.mark.sim, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[2]


def test_sigkill_loses_at_most_about_a_second_and_recovers(tmp_path):
    proc = spawn("trial", "--headless", "--task", "A", "--realtime", "--audio", "none", "--out", str(tmp_path),
                 cwd=ROOT, text=False)
    journal = tmp_path / "sub-01_task-A_run-1.journal"
    deadline = time.monotonic() + 60
    while not journal.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert journal.exists(), proc.stderr.read1().decode() if proc.poll() is not None else "no journal"
    started = time.monotonic()
    time.sleep(4.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    alive_s = time.monotonic() - started
    header, samples, onsets, events = read_journal(journal)
    logged_s = samples[-1, 0]
    # Real-time: the session clock ran about as long as the process lived; at most ~1 s
    # (plus the start-up before the journal appeared) is missing from the journal.
    assert alive_s - 1.5 < logged_s <= alive_s + 0.2
    path = recover(journal)
    assert path == tmp_path / "sub-01_task-A_run-1.npz" and not journal.exists()
    s = read_session(path)
    assert s.metadata["recovered"] is True and s.events[-1]["kind"] == "recovered"
    np.testing.assert_array_equal(s.t, samples[:, 0])
    np.testing.assert_array_equal(s.intensity, samples[:, 10])
    np.testing.assert_array_equal(s.beep_onsets, onsets)
    rebuilt = DiscomfortMap.from_samples(s.alpha_hat_deg, s.intensity).values
    np.testing.assert_array_equal(s.map, rebuilt)
    # the task's reference came back too
    np.testing.assert_array_equal(s.reference_map, load_task("A").reference_map().values)
    assert np.isfinite(float(s.intensity_score))


def test_normal_end_replaces_the_journal(tmp_path):
    r = cli("trial", "--headless", "--task", "fam", "--audio", "none", "--out", str(tmp_path), cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["sub-01_task-fam_run-1.npz"]


def test_recover_command_and_bad_journals(tmp_path):
    bad = tmp_path / "sub-01_task-A_run-1.journal"
    bad.write_bytes(b"not a journal")
    with pytest.raises(JournalError, match="not a bullet_therapy journal"):
        read_journal(bad)
    r = cli("recover", str(bad), cwd=ROOT)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    r = cli("recover", str(tmp_path / "empty"), cwd=ROOT)
    assert r.returncode == 2
