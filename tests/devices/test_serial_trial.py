"""A whole real-time trial on a potentiometer board (a fake one on a real pty), unplugged and
plugged back in mid-trial: the trial goes on, the fault is logged, nothing stale is drawn."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.discomfort_map import DiscomfortMap
from bullet_therapy.storage.session_file import read_session
from fake_board import FakeBoard

from cli_helpers import spawn

pytestmark = [pytest.mark.sim, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[2]


def test_unplug_and_replug_during_a_trial(tmp_path, monkeypatch):
    monkeypatch.setenv("BULLET_THERAPY_CONFIG", str(tmp_path / "config"))
    task = tmp_path / "short.json"
    task.write_text(json.dumps({"name": "short", "start_deg": [0, 0, 90], "waypoints_deg": [[0, 20, 90]],
                                "speed_deg_s": 3.0, "clouds": [{"center_deg": [0, 10, 90], "intensity": 0.8}]}))
    board = FakeBoard(tmp_path, value=700)      # a steady press of 700/1023
    try:
        proc = spawn("trial", "--headless", "--task", str(task), "--input", f"serial:{board.path}", "--audio", "none",
                     "--out", str(tmp_path / "runs"), cwd=ROOT)
        journal = tmp_path / "runs" / "sub-01_task-short_run-1.journal"
        deadline = time.monotonic() + 60
        while not journal.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(2.0)
        board.unplug()
        time.sleep(1.5)
        board.replug()
        out, err = proc.communicate(timeout=60)
    finally:
        board.close()
    assert proc.returncode == 0, err
    assert len(out.strip().splitlines()) == 1
    s = read_session(tmp_path / "runs" / "sub-01_task-short_run-1.npz")
    kinds = [e["kind"] for e in s.events]
    assert "input_fault" in kinds and "input_restored" in kinds
    t_fault = next(e["t"] for e in s.events if e["kind"] == "input_fault")
    t_back = next(e["t"] for e in s.events if e["kind"] == "input_restored")
    assert t_back > t_fault
    i = s.intensity
    # While faulted the input is NaN (never the stale 700/1023), before and after it is the press.
    faulted = (s.t >= t_fault) & (s.t < t_back)
    assert np.all(np.isnan(i[faulted])) and faulted.sum() > 50
    ok = np.isfinite(i)
    np.testing.assert_allclose(i[ok][10:], 700 / 1023, atol=1e-9)
    assert s.metadata["input"] == f"serial:{board.path}"
    # The robot held while the input was stale (after 200 ms of fault) and then finished its
    # path (20 deg at 3 deg/s plus the 1 s of ramps = 7.67 s of task time).
    ref_pe = s.alpha_ref_deg[:, 1]
    stale = (s.t > t_fault + 0.25) & (s.t < t_back)
    assert np.ptp(ref_pe[stale]) < 1e-9
    assert s.t[-1] > 7.66 + (t_back - t_fault) - 0.3
    assert ref_pe[-1] == 20.0
    # The map is the finite samples only.
    np.testing.assert_array_equal(s.map, DiscomfortMap.from_samples(s.alpha_hat_deg, i).values)
