"""The simulated participant against hand-worked beep sequences, its population and the loop."""

import math

import numpy as np
import pytest
from fake_world import FakeWorld

from bullet_therapy.beeps import schedule_onsets
from bullet_therapy.devices.inputs.base import SimInput
from bullet_therapy.participant import (SILENT_CYCLE_S, Cohort, ParticipantModel, Population,
                                        SimulatedParticipant, participant_seed, respond)
from bullet_therapy.trials.loop import TrialLoop
from bullet_therapy.trials.spec import TrialSpec, session_config
from bullet_therapy.tasks import load_task

#: A participant without any randomness or extrapolation: the hand-worked cases.
EXACT = dict(weber=0.0, noise_sd=0.0, gain_jitter=0.0, anticipation=0.0, detect_level=0.0)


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
    m = ParticipantModel(reaction_s=0.5, gain=0.8, motor_tau_s=0.1, **EXACT)
    # Beeps at 0 and 0.8 s: an interval of 0.8 s means 1.6 - 0.8 = 0.8 of discomfort,
    # noticed at the second onset and acted on 0.5 s later, at 1.3 s.
    press = drive(SimulatedParticipant(m), [0.0, 0.8, 1.6], 2.4)
    t = np.arange(len(press)) * 0.01
    assert np.all(press[t < 1.3 - 1e-9] == 0)
    # First-order approach to gain * percept = 0.64 with a 0.1 s time constant.
    k = int(round(2.3 / 0.01))
    assert press[k] == pytest.approx(0.64 * (1 - math.exp(-1.0 / 0.1)), abs=2e-3)


def test_a_slowdown_is_noticed_once_a_whole_interval_has_passed_without_a_beep():
    m = ParticipantModel(reaction_s=0.2, gain=1.0, motor_tau_s=0.0, **EXACT)
    # Three beeps 0.6 s apart (level 1), then silence until 3.0 s: after 1.2 + 0.6 = 1.8 s
    # the rhythm is known to be slower, and at 1.8 + e the level is at most 1.6 - (0.6 + e).
    press = drive(SimulatedParticipant(m), [0.0, 0.6, 1.2, 3.0], 2.9)
    t = np.arange(len(press)) * 0.01
    assert press[int(round(1.9 / 0.01))] == pytest.approx(1.0)        # still the last level
    k = int(round(2.3 / 0.01))                                         # knew at 2.1: elapsed 0.9
    assert press[k] == pytest.approx(SILENT_CYCLE_S - 0.9, abs=1e-9)
    assert np.all(np.diff(press[(t > 2.1) & (t < 2.9)]) <= 1e-12)      # falling, before the beep


def test_constant_reference_is_pressed_at_gain_times_reference():
    m = ParticipantModel(**EXACT)
    t = np.arange(0, 20, 0.01)
    for i_ref in (0.0, 0.3, 1.0):
        press, onsets = respond(t, np.full_like(t, i_ref), m)
        np.testing.assert_allclose(onsets, schedule_onsets(t, np.full_like(t, i_ref)))
        expected = 0.0 if m.gain * i_ref < m.release_level else m.gain * i_ref
        assert press[-1] == pytest.approx(expected, abs=1e-3)


def test_anticipation_extrapolates_a_rising_rate():
    t = np.arange(0, 30, 0.01)
    ramp = np.clip((t - 5) / 15, 0, 1)          # reference rising from 0 to 1 over 15 s
    plain, _ = respond(t, ramp, ParticipantModel(gain=1.0, **EXACT))
    ahead, _ = respond(t, ramp, ParticipantModel(gain=1.0, **{**EXACT, "anticipation": 0.8}))
    rising = (t > 8) & (t < 19)
    assert np.mean(ahead[rising] - plain[rising]) > 0.03       # closer to the reference
    assert np.mean(np.abs(ahead[rising] - ramp[rising])) < np.mean(np.abs(plain[rising] - ramp[rising]))


def test_heard_intervals_have_weber_noise():
    # With gain 1, no lag and no extrapolation, the press right after each beep is
    # 1.6 - heard interval; the heard interval is the true one times exp(weber * N(0, 1)).
    m = ParticipantModel(gain=1.0, motor_tau_s=0.0, reaction_s=0.0, weber=0.05, noise_sd=0.0,
                         gain_jitter=0.0, anticipation=0.0, detect_level=0.0)
    t = np.arange(0, 600, 0.01)
    press, onsets = respond(t, np.full_like(t, 0.5), m, seed=4)
    k = np.searchsorted(t, onsets[1:] + 0.005)
    levels = press[k[k < len(t)]]
    heard = SILENT_CYCLE_S - levels
    assert np.mean(heard) == pytest.approx(1.1, abs=0.01)
    assert np.std(np.log(heard / 1.1)) == pytest.approx(0.05, rel=0.15)


def test_silence_is_rarely_pressed_although_hearing_is_noisy():
    m = ParticipantModel()                      # the typical participant, noise and all
    t = np.arange(0, 300, 0.01)
    press, _ = respond(t, np.zeros_like(t), m, seed=2)
    assert np.mean(press > 0) < 0.05
    exact = drive(SimulatedParticipant(ParticipantModel(**{**EXACT, "noise_sd": 0.1}), seed=1),
                  [0, 1.6, 3.2, 4.8], 6.0)
    assert np.all(exact == 0)


def test_output_always_within_0_1_and_seeded():
    m = ParticipantModel(gain=1.0, noise_sd=0.2)
    t = np.arange(0, 30, 0.01)
    ref = 0.5 + 0.5 * np.sin(t)
    a, _ = respond(t, ref, m, seed=3)
    b, _ = respond(t, ref, m, seed=3)
    c, _ = respond(t, ref, m, seed=4)
    assert np.all((a >= 0) & (a <= 1))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_gain_jitter_varies_the_gain_from_trial_to_trial():
    m = ParticipantModel(gain=0.6, gain_jitter=0.06)
    gains = np.array([SimulatedParticipant(m, seed=s).gain for s in range(400)])
    assert np.median(gains) == pytest.approx(0.6, rel=0.02)
    assert np.std(np.log(gains)) == pytest.approx(0.06, rel=0.15)
    assert SimulatedParticipant(ParticipantModel(gain=0.6, gain_jitter=0.0), seed=3).gain == 0.6


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="gain"):
        ParticipantModel(gain=0)
    with pytest.raises(ValueError, match="reaction_s"):
        ParticipantModel(reaction_s=float("nan"))
    with pytest.raises(ValueError, match="weber"):
        ParticipantModel(weber=-0.1)
    with pytest.raises(ValueError, match="unknown"):
        ParticipantModel.from_dict({"gain": 0.5, "bravery": 1.0})


def test_model_round_trips_through_a_dict():
    m = Cohort(3).model(2)
    assert ParticipantModel.from_dict(m.to_dict()) == m


def test_population_draws_are_seeded_bounded_and_centred():
    pop = Population()
    a = [pop.draw(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    draws = [pop.draw(np.random.default_rng(s)) for s in range(400)]
    for name in ("reaction_s", "gain", "anticipation", "weber", "motor_tau_s", "noise_sd"):
        med, _, lo, hi = getattr(pop, name)
        v = np.array([getattr(d, name) for d in draws])
        assert np.all((v >= lo - 1e-12) & (v <= hi + 1e-12)), name
        assert np.median(v) == pytest.approx(med, rel=0.1), name
    assert pop.typical() == ParticipantModel()        # the defaults are the medians
    assert np.std([d.gain for d in draws]) == pytest.approx(pop.gain[1], rel=0.2)
    assert isinstance(ParticipantModel.draw(np.random.default_rng(0)), ParticipantModel)


def test_cohort_participants_depend_only_on_seed_and_number():
    assert Cohort(0).model(3) == Cohort(0).models(5)[2]
    assert Cohort(0).model(3) != Cohort(0).model(4)
    assert Cohort(0).model(3) != Cohort(1).model(3)
    assert participant_seed(0, 3) == participant_seed(0, 3) != participant_seed(0, 4)


def test_respond_replays_what_the_session_loop_drove():
    task = load_task("A")
    model = Cohort(0).model(1)
    loop = TrialLoop(task, FakeWorld(), SimInput(model, seed=5), session_config(TrialSpec(), task, None))
    loop.begin()
    loop.advance(loop.n_total)
    arrays, _ = loop.result()
    press, onsets = respond(arrays["t"], arrays["reference_intensity"], model, seed=5)
    np.testing.assert_array_equal(press, arrays["intensity"])
    np.testing.assert_allclose(onsets, arrays["beep_onsets"], atol=1e-12)
