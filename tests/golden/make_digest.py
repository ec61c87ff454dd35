"""The sha256 of every array of three reference trials: what a pure restructuring must leave
bit for bit as it is (issue 22). Run from the checkout's root:

    python tests/golden/make_digest.py            # print the digest as JSON
    python tests/golden/make_digest.py --write    # (re)write tests/golden/digest.json

The trials: task A with the simulated participant; task B with a simulated patient
(docs/example_patient.json) and a discomfort hold at 0.5; task C. Rewrite the file only when a
change is meant to alter the trials, and say so in the commit.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DIGEST = Path(__file__).resolve().parent / "digest.json"
TRIALS = {
    "A": {"task": "A"},
    "B_patient_hold": {"task": "B", "patient": str(ROOT / "docs" / "example_patient.json"),
                       "discomfort_stop": 0.5},
    "C": {"task": "C"},
}


def array_digest(value):
    """sha256 of an array's dtype, shape and bytes (C order)."""
    a = np.ascontiguousarray(np.asarray(value))
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def run_trial(options, out):
    """The saved arrays of one headless trial (no audio, seed 0) written under ``out``."""
    from bullet_therapy.trials.trial import Trial, TrialSpec

    trial = Trial.open(TrialSpec(audio="none", out=str(out), **options), accelerated_audio_note=False)
    try:
        trial.begin()
        trial.run()
        saved = trial.save()
    finally:
        trial.close()
    return saved.arrays


def digest(names=None):
    """``{trial: {array key: sha256}}`` for the trials named (all by default)."""
    result = {}
    with tempfile.TemporaryDirectory(prefix="bullet_therapy_golden_") as d:
        for name in names or TRIALS:
            arrays = run_trial(TRIALS[name], Path(d) / name)
            result[name] = {k: array_digest(v) for k, v in sorted(arrays.items())}
    return result


def where():
    """What the digest depends on besides the code: the same numbers need the same numpy and
    the same kind of processor (BLAS kernels round differently elsewhere)."""
    return {"numpy": np.__version__, "machine": platform.machine(), "python": platform.python_version()}


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    data = {"where": where(), "trials": digest()}
    text = json.dumps(data, indent=1, sort_keys=True) + "\n"
    if "--write" in sys.argv[1:]:
        DIGEST.write_text(text, encoding="utf-8")
        print(f"wrote {DIGEST}")
    else:
        print(text, end="")
