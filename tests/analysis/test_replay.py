"""Replay rebuilds a trial's map from its own log, delay-compensated files included."""

import numpy as np
import pytest

from bullet_therapy.analysis.compensate import compensate
from bullet_therapy.commands.app import run_trial
from bullet_therapy.trials.trial import TrialSpec
from bullet_therapy.analysis.replay import Replay
from bullet_therapy.storage.session_file import SessionFileError, read_session, write_session

pytestmark = [pytest.mark.sim]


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


def _spoilt(good, target, change):
    """``good``'s members with ``change(arrays, metadata)`` applied, written past the writer's checks."""
    import json

    with np.load(good, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files if k not in ("schema", "metadata")}
        meta, schema = json.loads(str(z["metadata"])), z["schema"]
    change(arrays, meta)
    with open(target, "wb") as f:
        np.savez(f, schema=schema, metadata=np.str_(json.dumps(meta)), **arrays)
    return target


def _set(key, index, value):
    def change(a, meta):
        a[key][index] = value
    return change


SPOILT = [(_set("intensity", 40, 1.5), "intensity"), (_set("intensity", 40, -0.1), "intensity"),
          (_set("alpha_hat_deg", (40, 1), np.nan), "alpha_hat_deg"), (_set("t", 40, 0.39), "t"),
          (lambda a, m: m.update(resolution_deg=0), "metadata.resolution_deg"),
          (_set("reference_map", (0, 0, 0), 1.5), "reference_map")]


@pytest.mark.parametrize("change, key", SPOILT)
def test_replay_refuses_a_file_it_cannot_play_in_one_line(trial, tmp_path, monkeypatch, capsys, change, key):
    from bullet_therapy.commands import cli
    from bullet_therapy.gui import replay_window

    bad = _spoilt(trial, tmp_path / "sub-01_task-A_run-2.npz", change)
    assert cli.main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{bad}: {key}: " in err[0] and "Traceback" not in err[0]
    # the window's own entry refuses it before a window exists: no Tk callback ever meets the value
    opened = []
    monkeypatch.setattr(replay_window.tk, "Tk", lambda *a, **k: opened.append(1))
    with pytest.raises(SessionFileError) as info:
        replay_window.run(str(bad))
    assert info.value.key == key and opened == []


def test_a_grid_replay_cannot_redraw_is_one_line_not_a_crash(tmp_path):
    from bullet_therapy.storage.session_file import empty_arrays, example_metadata

    a = empty_arrays([0.0, 4.0], [0.0, 4.0], [88.0, 92.0], 2)      # a patch, not the map's span
    a["t"] = np.array([0.0, 0.01])
    path = write_session(tmp_path / "patch.npz", a, example_metadata())
    with pytest.raises(SessionFileError) as info:
        Replay(path)
    assert info.value.key == "map" and "patch.npz" in str(info.value)
