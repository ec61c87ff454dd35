"""`trials.loop.TrialLoop` on the kinematic `FakeWorld` (tests/fake_world.py): the loop's own
bookkeeping (begin, the samples, how it ends, a protective stop, pause and resume, the
recorder) without PyBullet. The same loop on the real world is tested under `sim`
(test_session, test_safety, test_trial_ending)."""

import dataclasses

import numpy as np
import pytest
from fake_world import FakeWorld

from bullet_therapy.devices.inputs.base import SimInput
from bullet_therapy.trials.journal import read_journal
from bullet_therapy.participant import Cohort
from bullet_therapy.trials.loop import SAMPLE_COLUMNS, TrialLoop
from bullet_therapy.trials.spec import TrialSpec, session_config
from bullet_therapy.tasks import Task
from bullet_therapy.world_interface import World

#: PE 40 -> 48 at SE 90, 4 deg/s with 1 s of ramps (tasks.RAMP_S): 8 / 4 + 1 = 3 s, 300 samples at
#: 10 ms after the one at t = 0.
TASK = dict(name="fake", start_deg=[0, 40, 90], waypoints_deg=[[0, 40, 90], [0, 48, 90]], speed_deg_s=4.0)


def _loop(recorder=None, **config):
    task = Task(**TASK)
    world = FakeWorld()
    # a path without clouds, run as a reference task is (the robot moves the arm)
    spec = TrialSpec(**config)
    config = dataclasses.replace(session_config(spec, task, spec.run), mode="therapy")
    loop = TrialLoop(task, world, SimInput(Cohort(0).model(1), seed=3), config,
                     recorder=recorder)
    return loop, world


def test_the_fake_world_is_a_world():
    assert isinstance(FakeWorld(), World)
    assert not isinstance(object(), World)


def test_begin_checks_the_path_settles_at_the_start_and_logs_t0():
    loop, world = _loop()
    loop.begin()
    assert world.checked is not None and world.checked[0].tolist() == [0, 40, 90]
    assert world.modes == ["therapy"] and loop.k == 1 and loop.t == pytest.approx(0.01)
    np.testing.assert_array_equal(loop.last["alpha_hat"], [0.0, 40.0, 90.0])
    assert not loop.done and loop.ended_by is None


def test_the_loop_runs_to_the_path_end_and_the_state_is_the_reference():
    loop, world = _loop()
    loop.begin()
    assert loop.advance(loop.n_total) == 300       # and no more: the path has run out
    assert loop.done and loop.ended_by == "path_end" and not loop.stopped
    arrays, meta = loop.result()
    assert meta["ended_by"] == "path_end" and meta["completed"] is True
    n = len(arrays["t"])
    assert n == loop.n_total == 301                   # 3 s at 10 ms, both ends
    np.testing.assert_allclose(arrays["t"], np.arange(n) * 0.01, atol=1e-12)
    # the fake world is exactly where it was told to be: estimate = truth = reference
    np.testing.assert_array_equal(arrays["alpha_hat_deg"], arrays["alpha_ref_deg"])
    np.testing.assert_array_equal(arrays["alpha_true_deg"], arrays["alpha_ref_deg"])
    # from the first waypoint to the last
    assert arrays["alpha_ref_deg"][0].tolist() == [0.0, 40.0, 90.0]
    assert arrays["alpha_ref_deg"][-1].tolist() == pytest.approx([0.0, 48.0, 90.0], abs=1e-9)
    assert world.n_steps == 10 * (n - 1)              # ten 1 ms steps a sample after t = 0
    assert set(arrays) >= set(SAMPLE_COLUMNS)


def test_a_protective_stop_from_the_safety_readings_ends_it_compliant():
    loop, world = _loop()
    loop.begin()
    loop.advance(50)
    world.speed_m_s = 1.0                            # over the 0.25 m/s limit
    loop.advance(50)
    assert loop.done and loop.stopped and loop.ended_by == "stop"
    assert world.mode == "compliant"
    stops = [e for e in loop.events if e["kind"] == "protective_stop"]
    assert len(stops) == 1 and "end-effector speed 1.000 m/s" in stops[0]["detail"]
    assert stops[0]["t"] == pytest.approx(0.51)      # the first sample that read the speed
    arrays, meta = loop.result()
    assert len(arrays["t"]) == 52 and meta["completed"] is False


def test_pause_holds_logs_nothing_and_resume_goes_on():
    loop, world = _loop()
    loop.begin()
    loop.advance(30)
    k, clock = loop.k, loop.task_clock
    loop.pause()
    assert world.mode == "hold" and loop.paused
    assert loop.advance(10) == 0 and loop.k == k     # nothing runs while paused
    loop.idle(100)                                   # the physics goes on, the log does not
    assert loop.k == k and loop.task_clock == clock
    loop.resume()
    assert world.mode == "therapy" and not loop.paused
    loop.advance(loop.n_total)
    kinds = [e["kind"] for e in loop.events]
    assert kinds.count("pause") == 1 and kinds.count("resume") == 1
    assert loop.ended_by == "path_end" and loop.k == loop.n_total


def test_the_operator_ends_it_early():
    loop, world = _loop()
    loop.begin()
    loop.advance(20)
    loop.end()
    assert loop.done and loop.ended_by == "operator_end" and world.mode == "hold"
    loop.end("SIGTERM")                              # once: the first reason stays
    assert loop.ended_by == "operator_end"
    assert [e["kind"] for e in loop.events].count("trial_ended") == 1


class ListRecorder:
    """What `trial.JournalRecorder` is told, kept in memory."""

    def __init__(self):
        self.done, self.rows, self.flushes, self.opened_at = [0, 0, 0], [], 0, None

    def open(self, loop):
        self.opened_at = loop.k

    def flush(self, loop):
        rows, _, _, self.done = loop.logged_since(self.done)
        self.rows.append(rows)
        self.flushes += 1


def test_the_recorder_is_opened_at_begin_and_handed_every_second():
    rec = ListRecorder()
    loop, _ = _loop(recorder=rec, run=7)               # the run is settled before the loop is built
    loop.begin()
    assert rec.opened_at == 0 and loop.config.run == 7  # before sample 0; the run stays
    loop.advance(loop.n_total)
    assert rec.flushes == 3                           # at 1, 2 and 3 s of the 3.01 s logged
    got = np.concatenate(rec.rows)
    arrays, meta = loop.result()
    assert meta["run"] == 7
    np.testing.assert_array_equal(got[:, 0], arrays["t"][:len(got)])
    np.testing.assert_array_equal(got[:, 1:4], arrays["alpha_hat_deg"][:len(got)])
    assert len(got) == 300


def test_the_journal_recorder_writes_what_the_loop_logged(tmp_path):
    from bullet_therapy.trials.trial import JournalRecorder

    rec = JournalRecorder(tmp_path)
    loop, _ = _loop(recorder=rec, run=3)
    loop.begin()
    assert rec.path.name == "sub-01_task-fake_run-3.journal"   # the loop's run, reserved
    loop.advance(loop.n_total)
    rec.flush(loop)
    header, samples, onsets, events = read_journal(rec.path)
    arrays, _ = loop.result()
    assert header["metadata"]["task"] == "fake" and header["metadata"]["run"] == 3
    np.testing.assert_array_equal(samples[:, 0], arrays["t"])
    np.testing.assert_array_equal(samples[:, 4:7], arrays["alpha_true_deg"])
    np.testing.assert_array_equal(onsets, arrays["beep_onsets"])
