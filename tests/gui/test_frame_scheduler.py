"""The operator window's frame scheduler on a fake clock: which drawing each tick does, how far
the physics runs ahead before it, and what it learns from the time drawings and repaints take.
Every expected number is worked by hand from the periods (frame 25 ms, 3-D view and numbers
100 ms, tick 2 ms) and the moving averages (new = 0.8 old + 0.2 measured). No Tk: fast tier."""

from __future__ import annotations

import pytest

from bullet_therapy.gui.frame_scheduler import FrameScheduler


class FakeClock:
    """Stands still until told: ``clock.t = ...`` or ``clock.step(dt)``."""

    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t

    def step(self, dt):
        self.t += dt


def _scheduler(t=0.0):
    clock = FakeClock(t)
    return clock, FrameScheduler(clock=clock, tick_s=0.002, frame_s=0.025, camera_s=0.1, panel_s=0.1)


def _tick(clock, s, physics=True, camera_on=True, draw_s=0.0):
    """One tick of the window: returns what it drew (drawing takes ``draw_s`` on the clock)."""
    s.tick_started()
    kind = s.due(physics=physics, camera_on=camera_on)
    if kind is not None:
        t0 = clock()
        clock.step(draw_s)
        s.drawn(kind, t0, clock())
    return kind


def test_the_first_ticks_draw_a_frame_then_the_3d_view_then_the_numbers():
    clock, s = _scheduler()
    assert [_tick(clock, s) for _ in range(4)] == ["frame", "camera", "panel", None]
    # all three drawn at t = 0: each next one period on (half a period is sooner)
    assert s.next_at == {"frame": 0.025, "camera": 0.1, "panel": 0.1}


def test_without_a_trial_there_is_no_3d_view_and_its_turn_does_not_block_the_numbers():
    clock, s = _scheduler()
    assert [_tick(clock, s, physics=False) for _ in range(3)] == ["frame", "panel", None]
    assert s.next_at["camera"] == 0.0


def test_with_the_3d_view_off_its_turn_passes_and_takes_the_tick():
    clock, s = _scheduler()
    assert [_tick(clock, s, camera_on=False) for _ in range(3)] == ["frame", None, "panel"]
    assert s.next_at["camera"] == 0.1           # max(0 + 0.1, 0 + 0.05)


def test_a_frame_every_25_ms_of_a_steady_clock():
    clock, s = _scheduler()
    drawn = []
    for _ in range(100):                         # 100 ticks of 2 ms: t = 0 .. 0.198
        if _tick(clock, s, physics=False) == "frame":
            drawn.append(round(clock(), 3))
        clock.step(0.002)
    # due at 0, 0.025, 0.05, ...: the first tick at or after each (ticks at even ms)
    assert drawn == [0.0, 0.026, 0.05, 0.076, 0.1, 0.126, 0.15, 0.176]


def test_a_late_frame_is_not_made_up_by_a_burst():
    clock, s = _scheduler()
    assert _tick(clock, s) == "frame"            # next frame at 0.025
    clock.t = 0.2                                # the window stalled 200 ms
    assert _tick(clock, s) == "frame"
    # max(0.025 + 0.025, 0.2 + 0.0125): half a period after it was drawn, not 0.05 (a burst)
    assert s.next_at["frame"] == pytest.approx(0.2125)
    clock.t = 0.21
    assert s.due(physics=False, camera_on=True) == "panel"      # not a frame: 0.21 < 0.2125


def test_a_frame_that_comes_a_little_late_keeps_the_rate():
    clock, s = _scheduler()
    _tick(clock, s)
    clock.t = 0.03                               # 5 ms late
    assert _tick(clock, s) == "frame"
    assert s.next_at["frame"] == pytest.approx(0.05)           # max(0.05, 0.0425): on the beat


def test_the_3d_view_and_the_numbers_count_from_the_tick_the_frame_from_its_start():
    clock, s = _scheduler()
    _tick(clock, s)                              # the frame at 0
    clock.t = 0.01
    s.tick_started()
    assert s.due(physics=True, camera_on=True) == "camera"     # read at 0.01
    clock.t = 0.04                               # the physics ran ahead, then it was drawn
    s.drawn("camera", 0.04, 0.05)
    assert s.next_at["camera"] == pytest.approx(0.1)           # max(0 + 0.1, 0.01 + 0.05)
    clock.t = 0.2
    s.tick_started()
    assert s.due(physics=True, camera_on=True) == "frame"
    s.drawn("frame", 0.21, 0.22)                 # began after 10 ms of physics run ahead
    assert s.next_at["frame"] == pytest.approx(0.2225)         # max(0.05, 0.21 + 0.0125)


def test_the_cost_of_a_drawing_is_learnt_and_the_physics_runs_that_far_ahead():
    clock, s = _scheduler()
    assert s.lead("frame") == pytest.approx(0.004 + 0.002)     # the first guesses
    assert s.lead("camera") == pytest.approx(0.006 + 0.001)
    assert s.lead("panel") == 0.0                # the numbers are cheap: no lead
    costs = []
    for _ in range(3):                           # three frames taking 10 ms each
        s.redraw_soon()
        s.tick_started()
        assert s.due(physics=True, camera_on=True) == "frame"
        s.drawn("frame", clock(), clock() + 0.010)
        clock.step(0.010)
        costs.append(s.cost["frame"])
    # 0.8 * 0.004 + 0.2 * 0.010 = 0.0052; then 0.00616; then 0.006928
    assert costs == pytest.approx([0.0052, 0.00616, 0.006928])
    assert s.cost["camera"] == 0.006             # untouched


def test_the_repaint_after_a_drawing_is_the_gap_to_the_next_tick_less_one_tick():
    clock, s = _scheduler()
    _tick(clock, s, draw_s=0.004)                # a frame drawn 0 .. 0.004
    clock.t = 0.004 + 0.002 + 0.008              # the next tick 8 ms later than its period
    s.tick_started()
    assert s.repaint["frame"] == pytest.approx(0.8 * 0.002 + 0.2 * 0.008)     # 0.0032
    assert s.lead("frame") == pytest.approx(s.cost["frame"] + 0.0032)
    s.tick_started()                             # learnt once per drawing
    assert s.repaint["frame"] == pytest.approx(0.0032)


def test_a_long_pause_after_a_drawing_counts_as_at_most_50_ms_of_repaint():
    clock, s = _scheduler()
    _tick(clock, s)                              # a frame at 0
    clock.t = 3.0                                # a dialog held the window for 3 s
    s.tick_started()
    assert s.repaint["frame"] == pytest.approx(0.8 * 0.002 + 0.2 * 0.05)      # 0.0116


def test_a_tick_on_time_after_a_drawing_learns_a_zero_repaint():
    clock, s = _scheduler()
    _tick(clock, s, physics=False)               # frame
    clock.step(0.001)                            # sooner than one tick: no repaint
    _tick(clock, s, physics=False)               # learns the frame's repaint; draws the numbers
    assert s.repaint["frame"] == pytest.approx(0.8 * 0.002)
    clock.step(0.003)                            # 1 ms beyond the tick: the numbers' repaint
    s.tick_started()
    assert s.repaint["panel"] == pytest.approx(0.8 * 0.001 + 0.2 * 0.001)


def test_restart_makes_everything_due_again():
    clock, s = _scheduler()
    for _ in range(3):
        _tick(clock, s)
    clock.t = 0.01
    assert s.due(physics=True, camera_on=True) is None
    s.restart()
    assert [_tick(clock, s) for _ in range(3)] == ["frame", "camera", "panel"]
