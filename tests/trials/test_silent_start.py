"""An input silent from the start stops the trial (`bullet_therapy.trials.silent_start`), on the
kinematic `FakeWorld`: the verdict depends on what the device gave in the first seconds, not on
how the samples were paced (a headless tick of 10 samples, the GUI's of one or a few)."""

import math

import pytest
from fake_world import FakeWorld

from bullet_therapy.devices.inputs.base import InputSource
from bullet_therapy.errors import NotSaved, UsageError
from bullet_therapy.tasks import Task
from bullet_therapy.trials.loop import TrialLoop
from bullet_therapy.trials.silent_start import SILENT_START_S, SilentInput, SilentStart
from bullet_therapy.trials.spec import TrialSpec, session_config

#: 8 s along PE at SE 90: longer than the 5 s the watch waits.
TASK = dict(name="fake", start_deg=[0, 40, 90], waypoints_deg=[[0, 40, 90], [0, 68, 90]], speed_deg_s=4.0)


class BoardThatStops(InputSource):
    """A board that answers (a press of 0.3) for its first ``answers_s`` of the trial, then
    never again: faulted (NaN, not healthy) from then on, as `PotentiometerInput` is."""

    name = "serial:/dev/ttyTEST"

    def __init__(self, answers_s):
        self.answers_s = answers_s
        self.t = 0.0

    @property
    def healthy(self):
        return self.t < self.answers_s

    def read(self, t):
        self.t = t
        return 0.3 if t < self.answers_s else math.nan

    def counters(self):
        return {"lines_ok": int(round(100 * min(self.t, self.answers_s))), "bytes": 0}


def run(answers_s, tick, until_s=6.0):
    """Tick the loop ``tick`` samples at a time with the watch after each tick, as `Trial.tick`
    does, up to ``until_s``; returns (the `SilentInput` or None, session time, journal closed)."""
    task = Task(**TASK)
    loop = TrialLoop(task, FakeWorld(), BoardThatStops(answers_s), session_config(TrialSpec(), task, 1))
    loop.begin()
    watch, closed = SilentStart(loop.config.t_s), []
    try:
        while loop.t < until_s:
            loop.advance(tick)
            watch.update(loop, lambda: closed.append(loop.t))
    except SilentInput as e:
        return e, loop.t, closed
    return None, loop.t, closed


@pytest.mark.parametrize("tick", [1, 3, 10, 23])
def test_a_board_silent_after_half_a_second_stops_the_trial_just_past_5_s(tick):
    stopped, t, closed = run(0.5, tick)
    assert stopped is not None and closed == [t]                # the journal goes first
    assert SILENT_START_S < t <= SILENT_START_S + tick * 0.01 + 1e-9   # the first tick past 5 s
    assert str(stopped) == ("serial:/dev/ttyTEST: no reading to speak of in the first 5 s of the trial "
                            "(heard: lines_ok 50); the trial was stopped and nothing saved: check the "
                            "board and its cable")
    assert isinstance(stopped, UsageError) and isinstance(stopped, NotSaved)   # exit 2; the GUI: not saved


@pytest.mark.parametrize("tick", [1, 3, 10, 23])
def test_a_second_of_readings_and_then_a_fault_is_no_silent_start(tick):
    # Looked at every 0.1 s whatever the tick: 1.05 s of readings are ten looks, enough; the
    # fault after that is an event (the watchdog holds the robot), not a stop.
    stopped, t, closed = run(1.05, tick)
    assert stopped is None and closed == [] and t >= 6.0


@pytest.mark.parametrize("tick", [1, 3, 10, 23])
def test_a_burst_shorter_than_a_second_is_not_enough_whatever_the_ticks(tick):
    # 0.95 s of readings: nine looks, one short of a second's worth, however the samples ran
    stopped, _, _ = run(0.95, tick)
    assert stopped is not None
