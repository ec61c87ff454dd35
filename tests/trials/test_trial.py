"""The one trial lifecycle (bullet_therapy.trials.trial): every front end's first beep reaches its
sink, a finished trial is never lost (run clashes, signals, a full disk, a bad --out), and
recover assembles what it can. Real trials, a real tmpfs for the full disk, real signals."""

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.errors import NotSaved, UsageError
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.trials.trial import Trial, TrialSpec

from cli_helpers import cli, spawn
from conftest import wav_onsets

pytestmark = [pytest.mark.sim, pytest.mark.cli]


def assert_wav_matches(npz):
    s = read_session(npz)
    found = wav_onsets(Path(npz).with_suffix(".wav"))
    logged = s.beep_onsets[s.beep_onsets < float(s.t[-1]) - 0.3]     # beeps the track holds whole
    assert logged[0] == 0.0
    assert len(found) >= len(logged)
    # the 5 ms fade-in puts the envelope's threshold crossing a fraction of a ms after the onset
    np.testing.assert_allclose(found[: len(logged)], logged, atol=0.003)


# --------------------------------------------------------------------------- the first beep

def test_headless_wav_holds_every_beep_from_the_first(tmp_path, short_task):
    r = cli("trial", "--headless", "--task", short_task, "--audio", "wav", "--out", str(tmp_path / "runs"),
            timeout=300)
    assert r.returncode == 0, r.stderr
    assert_wav_matches(tmp_path / "runs" / "sub-01_task-short_run-1.npz")


def test_study_wav_holds_every_beep_from_the_first(tmp_path, short_task):
    out = tmp_path / "study"
    r = cli("study", "--participants", "1", "--repetitions", "1", "--tasks", short_task, "--audio", "wav", "--out",
            str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    assert_wav_matches(out / "sub-01" / "sub-01_task-short_run-1.npz")
    assert_wav_matches(out / "sub-01" / "sub-01_task-fam_run-1.npz")
    # a study shows no strain map, and its files say so
    assert read_session(out / "sub-01" / "sub-01_task-short_run-1.npz").metadata["strain_map"] is None


def test_gui_wav_holds_every_beep_from_the_first(xdisplay, tmp_path, short_task):
    import tkinter as tk

    from bullet_therapy.gui.operator_window import OperatorApp

    spec = TrialSpec(task=short_task, audio="wav", out=str(tmp_path / "runs"))
    app = OperatorApp(spec, root=tk.Tk(className="bullet_therapy"), autostart=True)
    try:
        assert app.pump(30, until=lambda: app.saved_path is not None), app.last_error
    finally:
        app.quit()
    assert_wav_matches(app.saved_path)


# --------------------------------------------------------------------------- never lost

def test_an_explicit_run_that_exists_is_refused_before_anything_runs(tmp_path, short_task):
    out = tmp_path / "runs"
    out.mkdir()
    (out / "sub-01_task-short_run-1.npz").write_bytes(b"a trial")
    t0 = time.perf_counter()
    r = cli("trial", "--headless", "--task", short_task, "--run", "1", "--audio", "none", "--out", str(out),
            timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "--run: 1: " in r.stderr and "exists" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["sub-01_task-short_run-1.npz"]   # nothing run
    assert time.perf_counter() - t0 < 20
    # a run set aside (.broken) or a side file does not count: the study's redo still works
    (out / "sub-01_task-short_run-1.npz").rename(out / "sub-01_task-short_run-1.npz.broken")
    (out / "sub-01_task-short_run-1.wav").write_bytes(b"")
    trial = Trial.open(TrialSpec(task=short_task, run=1, audio="none", out=str(out)))
    trial.close()
    # a live journal of the run counts
    (out / "sub-01_task-short_run-1.journal").write_bytes(b"BTJ1")
    with pytest.raises(UsageError, match="journal"):
        Trial.open(TrialSpec(task=short_task, run=1, audio="none", out=str(out)))


def test_a_clash_at_save_time_takes_the_next_run_and_says_so(tmp_path, short_task):
    out = tmp_path / "runs"
    trial = Trial.open(TrialSpec(task=short_task, audio="none", out=str(out)))
    try:
        trial.begin()
        trial.run()
        # another program writes run 1 while this trial runs (its journal has reserved it)
        (out / "sub-01_task-short_run-1.npz").write_bytes(b"someone else's")
        saved = trial.save()
    finally:
        trial.close()
    assert saved.path.name == "sub-01_task-short_run-2.npz" and "run-1" in saved.note
    assert read_session(saved.path).metadata["run"] == 2
    assert not list(out.glob("*.journal"))


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_a_headless_trial_saved(tmp_path, short_task, sig, status):
    out = tmp_path / "runs"
    proc = spawn("trial", "--headless", "--task", short_task, "--realtime", "--audio", "none", "--out", str(out))
    journal = out / "sub-01_task-short_run-1.journal"
    end = time.time() + 60
    while not journal.exists() and time.time() < end:
        time.sleep(0.05)
    time.sleep(1.0)                    # a second of the trial on the wall clock
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    path = out / "sub-01_task-short_run-1.npz"
    assert str(path) in stderr and signal.Signals(sig).name in stderr
    assert len(stdout.strip().splitlines()) == 1
    s = read_session(path)
    assert 0.5 < float(s.t[-1]) < 4.0            # ended early, not at the 5 s end of the path
    assert any(e["kind"] == "trial_ended" and signal.Signals(sig).name in e["detail"] for e in s.events)
    assert s.metadata["ended_by"] == "signal" and s.metadata["completed"] is False   # run again on resume
    assert not journal.exists()


@pytest.fixture
def tiny_disk(tmp_path):
    """A real 3 MB tmpfs (root only); yields (folder, fill) where fill() takes every free byte."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode().strip()})")

    def fill():
        with open(mnt / "filler", "wb") as f:
            try:
                while True:
                    f.write(b"\0" * 65536)
                    f.flush()
            except OSError:
                pass

    try:
        yield mnt, fill
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_keeps_the_data_and_says_where(tiny_disk, short_task):
    mnt, fill = tiny_disk
    trial = Trial.open(TrialSpec(task=short_task, audio="none", out=str(mnt / "runs")))
    try:
        trial.begin()
        trial.run()
        fill()
        with pytest.raises(NotSaved) as info:
            trial.save()
        msg = str(info.value)
        assert "\n" not in msg and str(mnt / "runs") in msg and "journal" in msg and "recover" in msg
        assert trial.saved is None and not list((mnt / "runs").glob("*.npz"))
        (mnt / "filler").unlink()               # room again: the same data saves
        saved = trial.save()
    finally:
        trial.close()
    s = read_session(saved.path)
    assert float(s.t[-1]) == pytest.approx(trial.loop.duration_s, abs=0.011)


def test_a_full_disk_at_the_command_line_is_exit_4(tiny_disk, short_task, monkeypatch, capsys):
    from bullet_therapy.commands import app

    mnt, fill = tiny_disk
    real_run = Trial.run

    def run_then_fill(self, *a, **k):
        real_run(self, *a, **k)
        fill()

    monkeypatch.setattr(Trial, "run", run_then_fill)
    status = app.run_trial(TrialSpec(task=short_task, audio="none", out=str(mnt / "runs")))
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 4
    assert "could not write the session file" in err[-1] and "journal" in err[-1]
    assert "saved" not in err[-1].split(";")[0]
    assert list((mnt / "runs").glob("*.journal"))          # the data is there to recover


def test_a_bad_out_is_refused_before_the_trial_runs(tmp_path, short_task):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("x")
    for out in (a_file, a_file / "runs"):
        r = cli("trial", "--headless", "--task", short_task, "--audio", "none", "--out", str(out), timeout=120)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("--out:")


def test_recover_out_assembles_the_good_journals_and_names_the_bad(tmp_path, short_task):
    runs = tmp_path / "runs"
    for run in (1, 2):
        trial = Trial.open(TrialSpec(task=short_task, audio="none", out=str(runs), run=run))
        trial.begin()
        trial.loop.advance(150)
        trial.loop.recorder.flush(trial.loop)      # a kill now would leave this journal
        trial.loop.world.close()
    (runs / "sub-01_task-short_run-3.journal").write_bytes(b"BTJ1garbage")
    safe = tmp_path / "elsewhere"
    r = cli("recover", str(runs), "--out", str(safe), timeout=120)
    assert r.returncode == 2
    assert sorted(Path(p).name for p in r.stdout.split()) == ["sub-01_task-short_run-1.npz",
                                                               "sub-01_task-short_run-2.npz"]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "run-3.journal" in lines[0] and "Traceback" not in r.stderr
    for run in (1, 2):
        assert read_session(safe / f"sub-01_task-short_run-{run}.npz").n_samples == 151
        assert (runs / f"sub-01_task-short_run-{run}.journal").exists()   # left in place with --out


def test_session_files_honour_the_umask(tmp_path, short_task):
    old = os.umask(0o022)
    try:
        trial = Trial.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
        try:
            trial.begin()
            trial.run()
            saved = trial.save()
        finally:
            trial.close()
    finally:
        os.umask(old)
    assert saved.path.stat().st_mode & 0o777 == 0o644


# --------------------------------------------------------------------------- --strain-map

@pytest.fixture
def strain_file(tmp_path):
    from bullet_therapy.storage.strain_map import THEIR_SHAPE

    path = tmp_path / "strain.npy"
    values = np.zeros(THEIR_SHAPE)
    values[23, 15, 22] = 3.0
    np.save(path, values)
    return path


def test_every_front_end_records_the_strain_map_it_was_given(tmp_path, short_task, strain_file, capsys):
    import hashlib

    from bullet_therapy.commands.cli import main
    from bullet_therapy.gui.controller import TrialController

    want = {"path": str(strain_file), "sha256": hashlib.sha256(strain_file.read_bytes()).hexdigest()}
    # headless: nothing to show it in, so the record is what the option does
    assert main(["trial", "--headless", "--task", short_task, "--audio", "none", "--strain-map", str(strain_file),
                 "--out", str(tmp_path / "headless")]) == 0
    assert read_session(tmp_path / "headless" / "sub-01_task-short_run-1.npz").metadata["strain_map"] == want
    # the GUI's trials (the operator window hands its TrialSpec, --strain-map and all, to its controller)
    ctl = TrialController()
    ctl.open(TrialSpec(task=short_task, audio="none", strain_map=str(strain_file), out=str(tmp_path / "gui")))
    try:
        ctl.go()
        ctl.end("operator")
        saved = ctl.save()
    finally:
        ctl.close()
    assert read_session(saved.path).metadata["strain_map"] == want
    # none given: null
    assert main(["trial", "--headless", "--task", short_task, "--audio", "none", "--out", str(tmp_path / "none")]) == 0
    assert read_session(tmp_path / "none" / "sub-01_task-short_run-1.npz").metadata["strain_map"] is None


def test_a_strain_map_that_cannot_be_read_is_one_line_before_the_trial_runs(tmp_path, short_task, capsys):
    from bullet_therapy.commands.cli import main
    from bullet_therapy.storage.strain_map import StrainMapError

    gone = tmp_path / "gone.npy"
    assert main(["trial", "--headless", "--task", short_task, "--strain-map", str(gone),
                 "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gone.npy: strain map: cannot read it" in err[0]
    assert not (tmp_path / "runs").exists()
    # the trial itself checks too (the GUI's set-up, a file gone since the command line looked)
    with pytest.raises(StrainMapError, match="gone.npy: strain map"):
        Trial.open(TrialSpec(task=short_task, audio="none", strain_map=str(gone), out=str(tmp_path / "runs")))
    assert not list((tmp_path / "runs").glob("*"))
