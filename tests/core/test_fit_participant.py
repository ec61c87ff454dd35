"""The participant model's fitted parameters: the code's defaults are what the fit prints.

`bench/fit_participant.py` fits the population medians of gain and anticipation on task A's
intensity score and mean delay, replaying the default cohort on the recorded path of a real
task-A trial; this runs it (about 15 s) and compares."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.participant import ParticipantModel, Population
from bullet_therapy.tasks import load_task

pytestmark = [pytest.mark.sim, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[2]


def test_the_code_defaults_are_the_fit_scripts_output():
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "fit_participant.py"), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    fitted = out["fitted"]
    pop, typical = Population(), ParticipantModel()
    assert fitted == {"gain": pop.gain[0], "anticipation": pop.anticipation[0]}
    assert fitted == {"gain": typical.gain, "anticipation": typical.anticipation}
    assert pop.typical() == typical
    # the delay target is met; the intensity target is reported, met or not
    assert abs(out["at_fitted"]["delay_s_A"] - 1.4) < 0.005


def test_the_recorded_paths_are_of_the_shipped_tasks():
    """The fit replays recorded estimated paths: they must belong to today's task files (the
    path does not depend on the reference, only on the waypoints, so the waypoints are
    checked: each recorded path ends where its task's path ends and follows it closely)."""
    for name in "ABC":
        with np.load(ROOT / "bench" / "data" / f"path-{name}-left.npz") as z:
            t, alpha = z["t"], z["alpha_hat_deg"]
        task = load_task(name)
        assert abs(t[-1] - task.path_duration_s) < 0.02
        err = np.abs(alpha - task.alpha_ref(t))
        assert err[:, 1:].max() < 3.0      # tracking within docs/speed.md's bound
