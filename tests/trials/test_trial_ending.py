"""How a trial ended, in its file (DESIGN.md section 3: ``ended_by``, ``completed``): every way a
real trial in the real PyBullet world can end, through the loop, the GUI's controller and
``recover``, read back from the session files."""

import numpy as np
import pytest

from bullet_therapy import trial_end
from bullet_therapy.gui.controller import TrialController
from bullet_therapy.devices.inputs.base import SimInput
from bullet_therapy.trials.journal import read_journal, recover
from bullet_therapy.trials.loop import TrialLoop
from bullet_therapy.trials.spec import session_config
from bullet_therapy.storage.session_file import read_session, write_session
from bullet_therapy.tasks import load_task
from bullet_therapy.trials.trial import Trial, TrialSpec
from bullet_therapy.sim.world import TherapyWorld
from fake_clock import Clock, run_for

pytestmark = [pytest.mark.sim]

@pytest.fixture(scope="module")
def world():
    w = TherapyWorld(side="left")
    yield w
    w.close()


def _loop(task, world, **config):
    # no hold timeout unless the test gives one (a headless trial's default is 5 s)
    spec = TrialSpec(**{"hold_timeout_s": None, **config})
    loop = TrialLoop(task, world, SimInput(seed=1), session_config(spec, task, None))
    loop.begin()
    return loop


def test_each_way_the_loop_ends_is_recorded_once(short_task, world):
    task = load_task(short_task)
    loop = _loop(task, world)
    assert "ended_by" not in loop.metadata() and "completed" not in loop.metadata()   # still running
    loop.advance(loop.n_total)
    meta = loop.metadata()
    assert (meta["ended_by"], meta["completed"]) == ("path_end", True)
    # the operator's End trial, a signal (as Trial.interrupt passes it), a stop, a fault
    for end, want in ((lambda lp: lp.end("by the operator"), "operator_end"),
                      (lambda lp: lp.end("SIGTERM"), "signal"),
                      (lambda lp: lp.end("by the SIGINT", ended_by="signal"), "signal"),
                      (lambda lp: lp.protective_stop("test"), "stop"),
                      (lambda lp: lp.protective_stop("internal error", fault=True), "fault")):
        loop = _loop(task, world)
        loop.advance(100)
        end(loop)
        assert loop.done and loop.advance(5) == 0
        end(loop)                                    # asking again changes nothing
        loop.protective_stop("afterwards")           # nor does a stop after it has ended
        arrays, meta = loop.result()
        assert (meta["ended_by"], meta["completed"]) == (want, False), want
        assert len(arrays["t"]) == 101
        # the same reading for a file with the keys as trial_end gives
        assert trial_end.ended_by(meta) == want and trial_end.completed(meta) is False
        assert trial_end.needs_rerun(meta) == (want in ("signal", "fault"))


def test_a_hold_that_outlasts_its_timeout_is_hold_limit(short_task, world):
    # The participant presses about 0.6 at the cloud: a stop level of 0.15 holds the robot,
    # which backs off, holds still, and the timeout ends the trial there.
    loop = _loop(load_task(short_task), world, discomfort_stop=0.15, hold_timeout_s=0.5)
    while not loop.done:                                 # held back: longer than its path
        loop.advance(loop.n_total)
    meta = loop.metadata()
    assert loop.ended == "hold_timeout" and loop.task_clock < loop.duration_s - 0.5
    assert (meta["ended_by"], meta["completed"]) == ("hold_limit", False)
    assert not trial_end.needs_rerun(meta)               # a result about the person: kept


def test_the_journal_header_says_nothing_of_the_ending_and_recover_writes_a_fault(tmp_path, short_task):
    trial = Trial.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    try:
        trial.begin()
        trial.loop.advance(150)
        trial.loop.recorder.flush(trial.loop)
        journal = trial.loop.recorder.path
        header, samples, _, _ = read_journal(journal)
        assert "ended_by" not in header["metadata"] and "completed" not in header["metadata"]
    finally:
        trial.close()                       # never saved, as if the process died: the journal is all
    s = read_session(recover(journal))
    assert s.metadata["recovered"] is True
    assert (s.metadata["ended_by"], s.metadata["completed"]) == ("fault", False)
    assert trial_end.ended_by(s.metadata) == "fault" and trial_end.needs_rerun(s.metadata)
    task = load_task(short_task)
    assert trial_end.completed(s.metadata, s.alpha_ref_deg, task.waypoints_deg[-1]) is False
    # a recovered file of the version before (no keys): even a crash after the reference reached
    # the end is no complete trial: it is run again
    old = {k: v for k, v in s.metadata.items() if k not in ("ended_by", "completed")}
    assert trial_end.ended_by(old) == "fault"
    assert trial_end.completed(old, [task.waypoints_deg[-1]], task.waypoints_deg[-1]) is False


@pytest.mark.parametrize("how, want", [("operator", "operator_end"), ("SIGTERM", "signal"),
                                       ("fault", "fault"), ("stop", "stop"), ("path", "path_end")])
def test_the_guis_trials_record_how_they_ended(tmp_path, short_task, how, want):
    clock = Clock()
    ctl = TrialController(clock=clock)
    ctl.open(TrialSpec(task=short_task, audio="none", out=str(tmp_path)))
    try:
        ctl.go()
        assert run_for(ctl, clock, 10.0 if how == "path" else 1.0) == (how == "path")
        if how in ("operator", "SIGTERM"):
            ctl.end(how)
        elif how in ("fault", "stop"):
            ctl.protective_stop("internal error in the GUI" if how == "fault" else "operator",
                                fault=how == "fault")
        s = read_session(ctl.save().path)
    finally:
        ctl.close()
    assert s.metadata["ended_by"] == want
    assert s.metadata["completed"] is (want == "path_end")
    if want == "path_end":
        np.testing.assert_allclose(s.alpha_ref_deg[-1], [0, 56, 90], atol=1e-6)   # the last waypoint


def test_the_reader_checks_the_ending_keys(tmp_path):
    from bullet_therapy.storage.session_file import SessionFileError, empty_arrays, example_metadata

    arrays = empty_arrays([0.0, 4.0], [0.0, 4.0], [88.0, 92.0], 2)
    arrays["t"] = np.array([0.0, 0.01])
    for k, (key, value) in enumerate((("ended_by", "path_end"), ("ended_by", None), ("completed", False),
                                      ("strain_map", {"path": "/x.npy", "sha256": "0" * 64}))):
        path = write_session(tmp_path / f"ok-{k}.npz", arrays, example_metadata(**{key: value}))
        assert read_session(path).metadata[key] == value
    for key, value in (("ended_by", "done"), ("ended_by", 3), ("completed", "yes"), ("completed", 1),
                       ("strain_map", "/x.npy"), ("strain_map", {"path": "/x.npy", "sha256": "abc"})):
        with pytest.raises(SessionFileError) as info:
            write_session(tmp_path / "bad.npz", arrays, example_metadata(**{key: value}))
        assert info.value.key == f"metadata.{key}" and "\n" not in str(info.value)
