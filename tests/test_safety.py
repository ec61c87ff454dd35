"""Safety: the hold and limit logic by hand-worked sequences, then in the real simulation."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from bullet_therapy.inputs import InputSource
from bullet_therapy.safety import BACK_OFF_RATE, DiscomfortHold, InputWatchdog, LimitMonitor
from bullet_therapy.session import SessionConfig, TrialLoop
from bullet_therapy.tasks import load_task
from bullet_therapy.trial import TrialSpec
from bullet_therapy.world import TherapyWorld

ROOT = Path(__file__).resolve().parent.parent


# -- the pure logic --------------------------------------------------------------------

def test_discomfort_hold_triggers_after_half_a_second_and_releases_after_one():
    h = DiscomfortHold(0.5)
    dt = 0.01
    # Below the level: advance, remembering the last safe task time.
    for k in range(100):
        assert h.update(k * dt, 0.2, k * dt) == (1.0, None)
    # At the level from t = 1.00: still advancing for 0.5 s, then hold and back off.
    out = [h.update(1.0 + k * dt, 0.7, 1.0 + k * dt) for k in range(51)]
    assert all(o == (1.0, None) for o in out[:50])
    assert out[50] == (BACK_OFF_RATE, "discomfort_hold")
    assert h.safe_clock == pytest.approx(0.99)
    # Backing off until the task clock is back at the safe time, then hold there.
    assert h.update(1.6, 0.9, 1.2)[0] == BACK_OFF_RATE
    assert h.update(1.7, 0.9, 0.99)[0] == 0.0
    # Below the level for less than 1 s: still holding; a relapse restarts the count.
    assert h.update(2.0, 0.1, 0.99) == (0.0, None)
    assert h.update(2.9, 0.1, 0.99) == (0.0, None)
    assert h.update(2.95, 0.8, 0.99) == (0.0, None)
    assert h.update(3.0, 0.1, 0.99) == (0.0, None)
    assert h.update(4.0, 0.1, 0.99) == (1.0, "discomfort_release")
    assert h.held_for(4.0) == 0.0


def test_discomfort_hold_ignores_nan_and_refuses_bad_levels():
    h = DiscomfortHold(0.5)
    assert h.update(0.0, float("nan"), 0.0) == (1.0, None)
    with pytest.raises(ValueError, match="level"):
        DiscomfortHold(0.0)


def test_input_watchdog_holds_after_200_ms_of_fault():
    w = InputWatchdog()
    assert not w.update(0.0, 0.3)
    assert not w.update(0.1, float("nan"))
    assert not w.update(0.29, float("nan"))
    assert w.update(0.30, float("nan"))
    assert w.update(0.35, 0.2, healthy=False)
    assert not w.update(0.40, 0.2)


def test_limit_monitor_speed_force_sustained_and_runaway():
    m = LimitMonitor()
    assert m.update(0.0, 0.1, 30.0) is None
    assert "speed" in m.update(0.0, 0.3, 30.0)
    m = LimitMonitor()
    assert m.update(1.0, 0.0, 70.0) is None
    assert m.update(1.05, 0.0, 70.0) is None
    assert m.update(1.07, 0.0, 50.0) is None          # dropped below: the count restarts
    assert m.update(1.08, 0.0, 70.0) is None
    assert "force" in m.update(1.18, 0.0, 70.0)
    assert "runaway" in LimitMonitor().update(0.0, float("nan"), 0.0)
    assert "runaway" in LimitMonitor().update(0.0, 0.0, 0.0, state_finite=False)


# -- in the simulation -----------------------------------------------------------------

class Scripted(InputSource):
    """A participant whose press is a function of session time (NaN = a faulted device)."""

    name = "scripted"

    def __init__(self, f):
        self.f = f

    def read(self, t):
        return self.f(t)


def run_trial(source, seconds, **config):
    task = load_task("A")
    world = TherapyWorld(side="left")
    loop = TrialLoop(task, world, source, SessionConfig(**config))
    loop.begin()
    while not loop.done and loop.t < seconds:
        loop.advance(10)
    return loop, world


def test_force_on_the_brace_stops_the_robot_within_one_cycle():
    loop, world = run_trial(Scripted(lambda t: 0.0), 2.0)
    try:
        # The person bears down on the brace, harder and harder (50 N/s): slow enough that
        # the robot yields below its speed limit, so the force limit is what stops it.
        seen = []
        while not loop.done:
            world.push([0.0, 0.0, -50.0 * (loop.t - 2.0)])
            loop.advance(1)
            seen.append((loop.last["t"], world.safety_readings()[1]))
        assert loop.stopped
        stop = [e for e in loop.events if e["kind"] == "protective_stop"]
        assert len(stop) == 1 and "force on the brace" in stop[0]["detail"], stop
        first_over = next(t for t, f in seen if f > 60.0)
        # Stopped once the force had stayed over 60 N for 100 ms (checked every 10 ms).
        assert stop[0]["t"] == pytest.approx(first_over + 0.1, abs=0.011)
        # The very next control cycle commands gravity compensation only: no stiffness left.
        world.push(None)
        world.step(loop.last["alpha_ref"], (0, 0, 0))
        st = world.status()
        assert st["mode"] == "compliant" and st["stiffness"] == (0.0, 0.0)
        q = [s[0] for s in p.getJointStates(world.robot, world._rj, physicsClientId=world.cid)]
        g = p.calculateInverseDynamics(world.robot, q, [0.0] * 7, [0.0] * 7, physicsClientId=world.cid)
        np.testing.assert_allclose(st["tau_nm"], g, atol=1.0)
    finally:
        world.close()


def test_overpowering_the_robot_trips_the_speed_limit():
    loop, world = run_trial(Scripted(lambda t: 0.0), 1.0)
    try:
        world.push([0.0, 0.0, 150.0])
        while not loop.done:
            loop.advance(1)
        kinds = [e["detail"] for e in loop.events if e["kind"] == "protective_stop"]
        assert loop.stopped and ("speed" in kinds[0] or "force" in kinds[0])
    finally:
        world.close()


def test_discomfort_hold_backs_off_holds_and_resumes():
    # Pressing hard from 8 s to 11 s of session time; the level is 0.5.
    press = lambda t: 0.9 if 8.0 <= t < 11.0 else 0.0  # noqa: E731
    loop, world = run_trial(Scripted(press), 20.0, discomfort_stop=0.5)
    try:
        arrays, meta = loop.result()
    finally:
        world.close()
    kinds = [(e["kind"], e["t"]) for e in meta["events"]]
    assert ("discomfort_hold", pytest.approx(8.5)) in [(k, pytest.approx(t)) for k, t in kinds] or \
        any(k == "discomfort_hold" and abs(t - 8.5) < 0.011 for k, t in kinds)
    t_release = next(t for k, t in kinds if k == "discomfort_release")
    assert t_release == pytest.approx(12.0, abs=0.011)   # 1 s below the level after 11 s
    t, ref = arrays["t"], arrays["alpha_ref_deg"][:, 1]
    task = load_task("A")
    # Up to the hold the reference is the task's; then it goes back to where the press began.
    before = t < 8.5
    np.testing.assert_allclose(ref[before], task.alpha_ref(t[before])[:, 1], atol=1e-6)
    safe_pe = task.alpha_ref(7.99)[1]
    held = (t > 9.5) & (t < 12.0)
    np.testing.assert_allclose(ref[held], safe_pe, atol=0.05)
    assert np.all(np.diff(ref[(t >= 8.5) & (t < 9.0)]) <= 1e-9)     # backing, never forward
    # After the release it advances again, and the trial still finishes its path.
    assert ref[-1] > ref[t < 12.0][-1] + 10


def test_a_faulted_input_holds_the_robot_until_it_is_back():
    press = lambda t: float("nan") if 5.0 <= t < 7.0 else 0.1  # noqa: E731
    loop, world = run_trial(Scripted(press), 10.0)
    try:
        arrays, _ = loop.result()
    finally:
        world.close()
    t, ref = arrays["t"], arrays["alpha_ref_deg"][:, 1]
    frozen = (t > 5.22) & (t < 7.0)
    assert np.ptp(ref[frozen]) < 1e-9                           # held, never advanced on stale input
    assert ref[t < 10.0][-1] > ref[frozen][0] + 5                # and moved on once it was back
    assert np.all(np.isnan(arrays["intensity"][(t >= 5.0) & (t < 7.0)]))


def test_headless_discomfort_hold_timeout_ends_saved_exit_0(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "run_app.py"), "trial", "--headless", "--task", "A",
                        "--discomfort-stop", "0.15", "--hold-timeout", "2", "--audio", "none",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "hold_timeout" in r.stdout
    assert (tmp_path / "sub-01_task-A_run-1.npz").exists()


def test_headless_protective_stop_saves_and_exits_3(tmp_path, monkeypatch, capsys):
    from bullet_therapy import app

    real = TherapyWorld.safety_readings
    calls = {"n": 0}

    def runaway_after_2_s(self):
        calls["n"] += 1
        speed, force, finite = real(self)
        return (speed, force, finite and calls["n"] < 200)   # the state goes non-finite at 2 s

    monkeypatch.setattr(TherapyWorld, "safety_readings", runaway_after_2_s)
    status = app.run_trial(TrialSpec(task="A", audio="none", out=str(tmp_path)))
    assert status == 3
    out, err = capsys.readouterr()
    assert "PROTECTIVE STOP" in out and "protective stop" in err
    from bullet_therapy.session_file import read_session
    s = read_session(tmp_path / "sub-01_task-A_run-1.npz")
    assert s.events[-1]["kind"] == "protective_stop" and s.t[-1] == pytest.approx(1.99)
