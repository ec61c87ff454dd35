"""The simulated participant against hand-worked beep sequences."""

import math

import numpy as np
import pytest

from bullet_therapy.beeps import schedule_onsets
from bullet_therapy.participant import ParticipantModel, SimulatedParticipant


def drive(p, onsets, t_end, dt=0.01):
    onsets = list(onsets)
    out = []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        heard = [o for o in onsets if o <= t + 1e-12]
        onsets = onsets[len(heard):]
        out.append(p.step(t, heard))
    return np.array(out)


def test_percept_is_the_heard_interval_acted_on_after_the_reaction_time():
    m = ParticipantModel(reaction_s=0.5, gain=0.8, motor_tau_s=0.1, noise_sd=0.0)
    # Beeps at 0 and 0.8 s: an interval of 0.8 s means 1.6 - 0.8 = 0.8 of discomfort,
    # noticed at the second onset and acted on 0.5 s later, at 1.3 s.
    press = drive(SimulatedParticipant(m), [0.0, 0.8], 5.0)
    t = np.arange(len(press)) * 0.01
    assert np.all(press[t < 1.3 - 1e-9] == 0)
    # First-order approach to gain * percept = 0.64 with a 0.1 s time constant.
    k = int(round(2.3 / 0.01))
    assert press[k] == pytest.approx(0.64 * (1 - math.exp(-1.0 / 0.1)), abs=2e-3)
    assert press[-1] == pytest.approx(0.64, abs=1e-3)


def test_constant_reference_is_pressed_at_gain_times_reference():
    m = ParticipantModel(noise_sd=0.0)
    t = np.arange(0, 20, 0.01)
    for i_ref in (0.0, 0.3, 1.0):
        onsets = schedule_onsets(t, np.full_like(t, i_ref))
        press = drive(SimulatedParticipant(m), onsets, 20.0)
        expected = 0.0 if m.gain * i_ref < m.release_level else m.gain * i_ref
        assert press[-1] == pytest.approx(expected, abs=1e-3)


def test_output_always_within_0_1_and_seeded():
    m = ParticipantModel(gain=1.0, noise_sd=0.2)
    t = np.arange(0, 30, 0.01)
    onsets = schedule_onsets(t, 0.5 + 0.5 * np.sin(t))
    a = drive(SimulatedParticipant(m, seed=3), onsets, 30.0)
    b = drive(SimulatedParticipant(m, seed=3), onsets, 30.0)
    c = drive(SimulatedParticipant(m, seed=4), onsets, 30.0)
    assert np.all((a >= 0) & (a <= 1))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_spring_return_no_press_without_discomfort():
    press = drive(SimulatedParticipant(ParticipantModel(noise_sd=0.1), seed=1), [0, 1.6, 3.2, 4.8], 6.0)
    assert np.all(press == 0)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="gain"):
        ParticipantModel(gain=0)
    with pytest.raises(ValueError, match="reaction_s"):
        ParticipantModel(reaction_s=float("nan"))
