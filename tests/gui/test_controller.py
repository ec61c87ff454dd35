"""The operator window's trial logic without a window (bullet_therapy.gui.controller): a real
trial through the real lifecycle, paced by a fake wall clock that the test moves on."""

import os
import signal
import time
from pathlib import Path

import pytest

from bullet_therapy.errors import NotSaved
from bullet_therapy.gui.controller import TrialController
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.trials.trial import TrialSpec

from cli_helpers import spawn

pytestmark = [pytest.mark.sim]

ROOT = Path(__file__).resolve().parents[2]


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def run_for(ctl, clock, seconds, dt=0.05):
    """Move the wall clock on by ``seconds``, ticking every ``dt``; True if the trial ended."""
    ended = False
    for _ in range(int(round(seconds / dt))):
        clock.now += dt
        for _ in range(10):          # a tick takes at most 20 samples: catch up like Tk would
            ran, over = ctl.tick()
            ended |= over
            if not ran:
                break
    return ended


def test_a_trial_runs_on_the_wall_clock_ends_and_saves_once(tmp_path, short_task):
    clock = Clock()
    samples = []
    ctl = TrialController(clock=clock, on_sample=lambda loop: samples.append(loop.t))
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    assert ctl.state == "running" and ctl.saved is None
    ctl.go()
    assert not run_for(ctl, clock, 1.0)
    assert ctl.loop.t == pytest.approx(1.0, abs=0.021)          # the session clock is the wall clock
    assert run_for(ctl, clock, 5.0) and ctl.state == "ended"
    saved = ctl.save()
    assert ctl.save() is saved and ctl.saved_paths == [saved.path]  # once
    s = read_session(saved.path)
    assert float(s.t[-1]) == pytest.approx(ctl.loop.duration_s, abs=0.011)
    assert s.beep_onsets[0] == 0.0
    ctl.close()
    assert ctl.state == "idle" and ctl.loop is None


def test_pause_stops_the_session_clock_and_resume_goes_on(tmp_path, short_task):
    clock = Clock()
    ctl = TrialController(clock=clock)
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    ctl.go()
    run_for(ctl, clock, 0.5)
    assert ctl.pause() and ctl.state == "paused" and ctl.sink.muted
    k = ctl.loop.k
    run_for(ctl, clock, 2.0)
    assert ctl.loop.k == k                                       # nothing logged while paused
    assert ctl.resume() and ctl.state == "running" and not ctl.sink.muted
    run_for(ctl, clock, 0.5)
    assert ctl.loop.t == pytest.approx(1.0, abs=0.031)           # the two seconds paused do not count
    assert [e["kind"] for e in ctl.loop.events].count("pause") == 1
    ctl.close()


def test_a_protective_stop_ends_the_trial_and_keeps_the_data(tmp_path, short_task):
    clock = Clock()
    ctl = TrialController(clock=clock)
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    ctl.go()
    run_for(ctl, clock, 1.0)
    assert ctl.protective_stop() and ctl.state == "ended"
    assert ctl.loop.world.mode == "compliant"
    saved = ctl.save()
    s = read_session(saved.path)
    assert any(e["kind"] == "protective_stop" for e in s.events)
    assert ctl.protective_stop()                 # after the save: the robot just lets go again
    assert len(read_session(saved.path).events) == len(s.events)
    ctl.close()


def test_a_failed_save_keeps_the_data_for_another_try(tmp_path, short_task):
    clock = Clock()
    ctl = TrialController(clock=clock)
    out = tmp_path / "runs"
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(out)))
    ctl.go()
    run_for(ctl, clock, 0.5)
    ctl.end("operator")
    journal = ctl.loop.recorder.path
    # the folder goes away under the trial: the session file cannot be written
    hidden = tmp_path / "hidden"
    out.rename(hidden)
    (tmp_path / "runs").write_text("now a file")
    with pytest.raises(NotSaved):
        ctl.save()
    assert ctl.saved is None and "could not write" in ctl.save_error
    (tmp_path / "runs").unlink()
    hidden.rename(out)
    assert journal.exists()
    saved = ctl.save()                          # the same data, once the folder is back
    assert saved.path.parent == out and ctl.save_error is None
    ctl.close()


@pytest.mark.cli
def test_the_gui_saves_on_sigterm(xdisplay, tmp_path, short_task):
    out = tmp_path / "runs"
    proc = spawn("gui", "--task", short_task, "--input", "sim", "--audio", "none", "--autostart", "--out", str(out),
                 env=dict(os.environ, PYTHONPATH=str(ROOT)))
    journal = out / "sub-01_task-short_run-1.journal"
    end = time.time() + 60
    while not journal.exists() and time.time() < end and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    path = out / "sub-01_task-short_run-1.npz"
    assert str(path) in stderr and not journal.exists()
    s = read_session(path)
    assert float(s.t[-1]) < ctl_duration(short_task)


def ctl_duration(task_path):
    from bullet_therapy.tasks import load_task

    return load_task(task_path).duration_s


def test_a_trial_that_cannot_keep_real_time_logs_it_once(tmp_path, short_task, capsys):
    """The wall clock runs on faster than the samples can be taken (a tick takes at most 20):
    the factor below 1, sustained over 5 s, is logged once and said on stderr."""
    clock = Clock()
    ctl = TrialController(clock=clock)
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    ctl.go()
    for _ in range(40):                   # 0.25 s of wall time a tick, at most 0.2 s of samples
        clock.now += 0.25
        ctl.tick()
    kinds = [e["kind"] for e in ctl.loop.events]
    assert kinds.count("realtime_factor_low") == 1
    detail = next(e["detail"] for e in ctl.loop.events if e["kind"] == "realtime_factor_low")
    factor = float(detail.split("x")[0])
    assert 0.7 < factor < 0.85            # at most 0.2 s of samples per 0.25 s (less around a re-base)
    assert capsys.readouterr().err.count("real time") == 1
    ctl.close()
