"""Replay rebuilds a trial's map from its own log, delay-compensated files included."""

import numpy as np
import pytest

from bullet_therapy.analysis import compensate
from bullet_therapy.app import run_trial
from bullet_therapy.trial import TrialSpec
from bullet_therapy.replay import Replay
from bullet_therapy.session_file import read_session, write_session


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    assert run_trial(TrialSpec(task="A", out=str(out), audio="none")) == 0
    return out / "sub-01_task-A_run-1.npz"


def test_replay_ends_on_the_files_map_and_is_partial_before(trial):
    s = read_session(trial)
    r = Replay(trial)
    r.advance_to(s.t[len(s.t) // 2])
    assert r.k == len(s.t) // 2 + 1 and not r.done
    assert r.map.values.max() <= s.map.max()
    r.advance_to(1e9)
    assert r.done
    np.testing.assert_array_equal(r.map.values, s.map)
    np.testing.assert_array_equal(r.reference.values, s.reference_map)
    t, i, ref = r.history(5.0, 6.0)
    assert t[0] == pytest.approx(5.0) and t[-1] == pytest.approx(6.0) and len(i) == len(ref) == 101


def test_replay_of_a_delay_compensated_copy(trial, tmp_path):
    arrays, meta = compensate(read_session(trial), 1.2)
    path = write_session(tmp_path / "sub-01_task-A_run-1.npz", arrays, meta)
    r = Replay(path)
    r.advance_to(1e9)
    np.testing.assert_allclose(r.map.values, arrays["map"], atol=1e-12)
