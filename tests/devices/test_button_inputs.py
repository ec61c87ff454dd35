"""Keyboard and on-screen slider as the paper's spring-return button (Sec. II-C)."""

import os
import shutil
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from bullet_therapy.devices.inputs import buttons as button_inputs
from bullet_therapy.devices.inputs.buttons import (
    ARROW_RATE_PER_S, AUTOREPEAT_WINDOW_S, KEY_TABLE, EventClock, KeyboardInput, SliderInput,
)
from bullet_therapy.devices.inputs.base import InputSource

T_S = 0.01


def _reads(src, t0, t1, dt=T_S):
    ts = np.arange(round(t0 / dt), round(t1 / dt) + 1) * dt
    return ts, np.array([src.read(t) for t in ts])


def _press_to(kb, level, t):
    """What a participant does to reach ``level`` from ``t``: hold the nearest digit, then
    an arrow for as long as the rest takes. Returns the time the level is reached."""
    d = min(max(int(round(level * 10)), 1), 10)
    kb.key_down(str(d % 10), t)
    rest = level - d / 10
    if abs(rest) < 1e-12:
        return t
    arrow = "Up" if rest > 0 else "Down"
    kb.key_down(arrow, t)
    t_up = t + abs(rest) / ARROW_RATE_PER_S
    kb.key_up(arrow, t_up)
    return t_up


def _autorepeat(kb, key, t0, t1, period=1 / 25, gap=0.0):
    """X autorepeat while ``key`` is held: KeyRelease/KeyPress pairs ``gap`` apart."""
    t = t0
    while t < t1:
        kb.key_up(key, t)
        kb.key_down(key, t + gap)
        t += period


def test_interface():
    kb = KeyboardInput()
    assert isinstance(kb, InputSource) and kb.name == "keyboard"
    assert kb.healthy and kb.poll_events() == [] and kb.read(0.0) == 0.0
    assert SliderInput().name == "slider" and SliderInput().read(3.0) == 0.0
    kb.close()


def test_released_is_zero_and_digits_are_levels():
    kb = KeyboardInput()
    for d, level in [("1", 0.1), ("5", 0.5), ("9", 0.9), ("0", 1.0), ("KP_3", 0.3)]:
        kb.key_down(d, 10.0)
        assert kb.read(10.5) == pytest.approx(level, abs=1e-12)
        kb.key_up(d, 11.0)
        assert kb.read(11.1) == 0.0
    kb.key_down("Up", 20.0)          # the arrows alone do nothing: the button is released
    assert kb.read(21.0) == 0.0
    kb.key_down("a", 22.0)           # nor do other keys
    assert kb.read(22.5) == 0.0


def test_reach_037_within_1s_and_hold_it_5s_without_drift():
    kb = KeyboardInput()
    t_reached = _press_to(kb, 0.37, 0.0)     # "4", then Down for 0.3 s
    assert t_reached <= 1.0
    ts, x = _reads(kb, 0.0, 6.5)
    assert x[0] == pytest.approx(0.4)
    reached = ts[np.flatnonzero(np.abs(x - 0.37) < 1e-9)[0]]
    assert reached <= t_reached + AUTOREPEAT_WINDOW_S + T_S <= 1.0
    held = x[(ts >= 1.0) & (ts <= 6.5)]
    assert held.size >= 500 and np.ptp(held) == 0.0 and held[0] == pytest.approx(0.37, abs=1e-9)


@given(st.floats(0.01, 1.0))
def test_any_level_is_reachable_within_1s(level):
    kb = KeyboardInput()
    t = _press_to(kb, level, 0.0)
    assert t <= 1.0 + 1e-9
    assert kb.read(t + AUTOREPEAT_WINDOW_S) == pytest.approx(level, abs=1e-9)
    assert kb.read(t + 5.0) == pytest.approx(level, abs=1e-9)


@pytest.mark.parametrize("gap", [0.0, 0.001, 0.005, 0.02])
def test_autorepeat_pairs_do_not_dip(gap):
    kb = KeyboardInput()
    kb.key_down("6", 0.0)
    # X starts repeating after ~0.66 s, 25 per second; reads interleave at every ms, so some
    # fall between a pair's release and its press.
    _autorepeat(kb, "6", 0.66, 5.0, gap=gap)
    ts, x = _reads(kb, 0.0, 5.0, dt=0.001)
    assert np.all(x == pytest.approx(0.6, abs=1e-12))


def test_autorepeat_of_an_arrow_keeps_the_ramp_straight():
    kb = KeyboardInput()
    kb.key_down("2", 0.0)
    kb.key_down("Up", 1.0)
    _autorepeat(kb, "Up", 1.66, 3.0, gap=0.0)
    kb.key_up("Up", 3.0)
    ts, x = _reads(kb, 1.0, 3.0)
    np.testing.assert_allclose(x, 0.2 + ARROW_RATE_PER_S * (ts - 1.0), atol=1e-9)
    assert kb.read(4.0) == pytest.approx(0.4, abs=1e-9)


def test_a_real_release_springs_back():
    kb = KeyboardInput()
    kb.key_down("8", 0.0)
    _autorepeat(kb, "8", 0.66, 2.0)
    kb.key_up("8", 2.0)
    ts, x = _reads(kb, 2.0, 3.0, dt=0.001)
    assert np.all(x[ts < 2.0 + AUTOREPEAT_WINDOW_S - 1e-9] == pytest.approx(0.8))
    assert np.all(x[ts >= 2.0 + AUTOREPEAT_WINDOW_S - 1e-9] == 0.0)
    # A new press after the window is a new press, from the digit's own level.
    kb.key_down("3", 3.5)
    assert kb.read(3.6) == pytest.approx(0.3)


def test_release_is_dated_at_the_release_even_when_read_late():
    kb = KeyboardInput()
    kb.key_down("5", 0.0)
    kb.key_down("Up", 1.0)
    kb.key_up("Up", 1.2)             # +2 %
    assert kb.read(1.23) == pytest.approx(0.523)   # not yet believed: still ramping
    assert kb.read(2.0) == pytest.approx(0.52)     # believed, dated 1.2


def test_several_digits_the_last_one_counts():
    kb = KeyboardInput()
    kb.key_down("3", 0.0)
    kb.key_down("7", 0.5)
    assert kb.read(0.6) == pytest.approx(0.7)
    kb.key_up("7", 1.0)
    assert kb.read(1.1) == pytest.approx(0.3)      # back to the one still held
    kb.key_down("Down", 1.1)
    kb.key_up("Down", 1.2)
    assert kb.read(1.3) == pytest.approx(0.29)
    kb.key_up("3", 1.5)
    assert kb.read(1.6) == 0.0


def test_holding_up_at_full_does_not_wind_up():
    kb = KeyboardInput()
    kb.key_down("9", 0.0)
    kb.key_down("Up", 0.0)
    kb.key_up("Up", 5.0)             # 1 s to reach 100 %, then 4 s against the stop
    assert kb.read(5.1) == 1.0
    kb.key_down("Down", 6.0)
    kb.key_up("Down", 6.1)
    assert kb.read(6.2) == pytest.approx(0.99)     # Down acts at once


def test_release_all_when_the_window_loses_focus():
    kb = KeyboardInput()
    kb.key_down("4", 0.0)
    kb.key_down("Up", 0.0)
    kb.release_all(1.0)
    assert kb.read(1.0) == 0.0 and kb.level_keys_held == ()
    kb.key_down("4", 2.0)
    assert kb.read(2.1) == pytest.approx(0.4)      # the arrow went up with the rest


def test_key_table_documents_the_keys():
    keys = " ".join(k for k, _ in KEY_TABLE)
    for k in ("1", "9", "0", "Up", "Down"):
        assert k in keys
    assert "10 %/s" in button_inputs.__doc__ and "40 ms" in button_inputs.__doc__


def test_slider_springs_back():
    s = SliderInput()
    s.drag(0.45, 0.0)
    ts, x = _reads(s, 0.0, 3.0)
    assert np.all(x == 0.45) and s.dragging
    s.drag(1.7, 3.0)
    assert s.read(3.0) == 1.0
    s.drag(-0.2, 3.1)
    assert s.read(3.1) == 0.0
    s.drag(0.8, 3.2)
    s.release(4.0)
    assert s.read(4.0) == 0.0 and not s.dragging
    s.drag(float("nan"), 5.0)
    assert s.read(5.0) == 0.0
    with pytest.raises(ValueError, match="finite"):
        s.drag(0.5, float("inf"))


def test_event_clock():
    now = [50.0]
    c = EventClock(clock=lambda: now[0])
    assert c(1000) == 50.0
    now[0] = 50.7
    assert c(1500) == pytest.approx(50.5)           # handled late: when it happened
    assert c(1690) == pytest.approx(50.69)
    assert c(0) == 50.7                             # event_generate: no time
    # the X server's ms counter wraps at 2**32
    now = [10.0]
    c = EventClock(clock=lambda: now[0])
    assert c(2 ** 32 - 100) == 10.0
    now[0] = 10.2
    assert c(100) == pytest.approx(10.2)
    # a clock jump (the machine slept): stamped now, estimate restarted
    now[0] = 500.0
    assert c(300) == 500.0
    now[0] = 500.05
    assert c(310) == pytest.approx(500.01)
    assert c(400) == pytest.approx(500.05)           # never in the future


def test_docstring_examples():
    import doctest
    assert doctest.testmod(button_inputs).failed == 0


# --------------------------------------------------------------------------- a real Tk window

@pytest.fixture
def xvfb(xdisplay):
    """The session's private X server (never the user's desktop: keys are sent to it)."""
    if shutil.which("xdotool") is None:
        pytest.skip("no xdotool here (apt-get install xdotool)")
    return xdisplay


def test_tk_window_with_x_autorepeat(xvfb):
    import tkinter

    try:
        root = tkinter.Tk(screenName=xvfb)
    except tkinter.TclError as e:
        pytest.skip(f"Tk cannot open {xvfb}: {e}")
    kb = KeyboardInput()
    stamp = EventClock(time.monotonic)
    raw = []

    def down(e):
        raw.append(("down", e.keysym))
        kb.key_down(e.keysym, stamp(e.time))

    def up(e):
        raw.append(("up", e.keysym))
        kb.key_up(e.keysym, stamp(e.time))

    env = dict(os.environ, DISPLAY=xvfb)

    def xdotool(*args):
        subprocess.run(["xdotool", *args], env=env, check=True, timeout=10)

    def run(seconds):
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            root.update()
            out.append(kb.read(time.monotonic()))
            time.sleep(0.003)
        return np.array(out)

    try:
        root.geometry("200x100")
        root.bind("<KeyPress>", down)
        root.bind("<KeyRelease>", up)
        root.update()
        root.focus_force()
        root.update()
        xdotool("keydown", "4")
        held = run(1.6)                       # X starts repeating after 0.66 s
        n_repeats = raw.count(("up", "4"))
        if n_repeats == 0:
            pytest.skip("this X server does not autorepeat XTEST keys")
        assert n_repeats >= 10
        assert np.all(held[held.size // 10:] == pytest.approx(0.4))   # no dip at any read
        xdotool("keydown", "Down")
        time.sleep(0.2)                       # Tk busy: the events wait in the queue
        xdotool("keyup", "Down")
        run(0.1)
        level = kb.read(time.monotonic())
        assert 0.37 < level < 0.385           # held ~0.2 s (+ xdotool's start-up) at 10 %/s
        steady = run(0.5)
        assert np.ptp(steady) == 0.0
        xdotool("keyup", "4")
        after = run(0.3)
        assert after[-1] == 0.0 and np.all(after[np.flatnonzero(after == 0)[0]:] == 0)
    finally:
        root.destroy()
