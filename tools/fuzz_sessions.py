"""Fuzzing session files whose archive is sound but whose values a reader cannot use (issue
21): a NaN or infinite estimated state where the intensity is finite (one ``n/a`` in an
imported TSV), repeated or backward time stamps, a grid step of 0 or one the axes do not have,
and levels (intensities, maps) outside [0, 1]; beside them the edges that are fine (a level of
exactly 0 or 1, a NaN press, a state lost where nothing was pressed).

Each mutated file goes through the three readers a user meets, in this process (the command
line itself is run in subprocesses by `tools.fuzz`), and each must answer in one
line: `session_file.read_session` refuses it naming the file and the key (or reads it, for an
edge case); ``analyze`` (`commands.analyze.run_analyze`) on a folder of it and a good file skips it in
one line and analyses the other (exit 0); ``replay`` (`gui.replay_window.run`, without a
display) refuses it in one line before any window, where a good file gets as far as the window
(one line: no display) and `replay.Replay` plays it to its end. A refusal where the case
expected none, or none where it expected one, is a crash.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["fuzz_session_values", "mutate_session"]

_LEVEL_KEYS = ("intensity", "reference_intensity", "felt_intensity")
_MAP_KEYS = ("map", "reference_map", "true_discomfort_map")


def mutate_session(arrays, metadata, rng):
    """Change one value of a good session (in place) the way a hand edit, an importer or another
    program might; returns ``(what, the key a reader must name, or None when it must read it)``."""
    n = len(arrays["t"])
    k = rng.randrange(1, n)
    kind = rng.choice(["state", "state", "time", "time", "grid", "level", "level", "map", "edge", "edge"])
    if kind == "state":
        pressed = np.flatnonzero(np.isfinite(arrays["intensity"]))
        j = int(rng.choice(pressed))
        arrays["alpha_hat_deg"][j, rng.randrange(3)] = rng.choice([math.nan, math.inf, -math.inf])
        return f"alpha_hat_deg[{j}] not finite, intensity finite", "alpha_hat_deg"
    if kind == "time":
        arrays["t"][k] = arrays["t"][k - 1] - rng.choice([0.0, 0.0, 1e-9, 0.005, 1.0])
        return f"t[{k}] repeats or goes back", "t"
    if kind == "grid":
        step = float(arrays["ar_deg"][1] - arrays["ar_deg"][0])
        value = rng.choice([0, 0.0, -step, -1e-12, "4", True, step / 2, step * 2])
        metadata["resolution_deg"] = value
        return f"resolution_deg {value!r}", "metadata.resolution_deg"
    if kind == "level":
        key = rng.choice(_LEVEL_KEYS)
        value = rng.choice([1.5, -0.1, 1.0 + 1e-6, -1e-6, 7.0, math.inf, -math.inf])
        arrays[key][k] = value
        return f"{key}[{k}] = {value!r}", key
    if kind == "map":
        key = rng.choice(_MAP_KEYS)
        cell = tuple(rng.randrange(s) for s in arrays[key].shape)
        value = rng.choice([1.2, -0.5, 2.0, math.inf])
        arrays[key][cell] = value
        return f"{key}{list(cell)} = {value!r}", key
    edge = rng.choice(["zero", "one", "nan", "lost", "grid", "later"])
    if edge in ("zero", "one", "nan"):
        key = rng.choice(_LEVEL_KEYS)
        arrays[key][k] = {"zero": 0.0, "one": 1.0, "nan": math.nan}[edge]
    elif edge == "lost":             # no state and no press at the same sample: a faulted input
        arrays["intensity"][k] = math.nan
        arrays["alpha_hat_deg"][k] = math.nan
    elif edge == "grid":
        metadata["resolution_deg"] = float(arrays["ar_deg"][1] - arrays["ar_deg"][0])
    else:                            # a later time stamp keeps t increasing
        arrays["t"][k:] += 0.5
    return f"edge: {edge} at {k}", None


def _good_session(path):
    """A small session every reader can use: a press, a reference intensity and a felt one at
    every sample (so that each level can be spoilt), on a coarse grid replay redraws."""
    from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session

    ax = (np.arange(-90, 91, 30.0), np.arange(-20, 161, 30.0), np.arange(0, 145, 30.0))
    n = 40
    arrays = empty_arrays(*ax, n=n)
    arrays["t"] = np.arange(n) * 0.02
    arrays["alpha_hat_deg"] = np.column_stack([np.zeros(n), np.linspace(10, 70, n), np.full(n, 90.0)])
    arrays["intensity"] = 0.5 + 0.5 * np.sin(np.arange(n) / 6.0)
    arrays["reference_intensity"] = arrays["felt_intensity"] = np.linspace(0.0, 1.0, n)
    return write_session(path, arrays, example_metadata(participant="01", task="A", run=1))


def _write_raw(path, arrays, metadata, schema):
    """The file as another program would write it: numpy alone, past the writer's checks."""
    with open(path, "wb") as f:
        np.savez(f, schema=np.str_(schema), metadata=np.str_(json.dumps(metadata)), **arrays)


def _lines(text):
    return [line for line in text.splitlines() if line.strip()]


def _analyze(directory, report):
    """``analyze DIRECTORY --out REPORT``: (exit status, stderr lines)."""
    from bullet_therapy.commands.analyze import run_analyze

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()):
        status = run_analyze(str(directory), str(report), stream=err)
    return status, _lines(err.getvalue())


def _replay(path):
    """``replay PATH`` without a display: (exit status, stderr lines) as the command line
    turns them out (a `errors.BadInput` is one line, exit 2)."""
    from bullet_therapy.errors import BadInput
    from bullet_therapy.gui import replay_window

    display = os.environ.pop("DISPLAY", None)
    try:
        replay_window.run(str(path))
        return 0, []
    except BadInput as e:
        return 2, str(e).splitlines()
    finally:
        if display is not None:
            os.environ["DISPLAY"] = display


def _judge_case(path, key, good_dir, report):
    """``None`` when every reader answered as the case expects, else what went wrong."""
    from bullet_therapy.analysis.replay import Replay
    from bullet_therapy.storage.session_file import SessionFileError, read_session

    try:
        read_session(path)
        if key is not None:
            return f"read_session accepted it (expected a refusal naming {key})"
    except SessionFileError as e:
        if key is None:
            return f"read_session refused an edge case: {e}"
        if e.key != key or str(path) not in str(e) or "\n" in str(e):
            return f"read_session's refusal does not name the file and {key}: {e}"
    status, lines = _analyze(good_dir, report)
    wanted = [] if key is None else [f"{path.name}: {key}"]
    if status != 0 or len(lines) != len(wanted) or any(w not in line for w, line in zip(wanted, lines)):
        return f"analyze: exit {status}, stderr {lines!r} (expected exit 0 and {wanted!r})"
    status, lines = _replay(path)
    if status != 2 or len(lines) != 1 or "Traceback" in "".join(lines):
        return f"replay: exit {status}, stderr {lines!r} (expected one line, exit 2)"
    if key is not None and f"{path}: {key}" not in lines[0]:
        return f"replay's refusal does not name the file and {key}: {lines[0]}"
    if key is None:
        if "display" not in lines[0]:
            return f"replay refused an edge case: {lines[0]}"
        r = Replay(path)
        r.advance_to(math.inf)
        r.history(0.0, r.duration_s)
        if not r.done:
            return "replay did not play the file to its end"
    return None


def fuzz_session_values(cases, seed=0):
    """Mutated values in sound session archives (`mutate_session`) through ``read_session``,
    ``analyze`` and ``replay`` (`_judge_case`)."""
    from tools.fuzz_common import Outcome
    from bullet_therapy.storage.session_file import SCHEMA

    rng = random.Random(seed)
    out = Outcome("session values")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        study = tmp / "study"
        study.mkdir()
        good = _good_session(study / "sub-01_task-A_run-1.npz")
        with np.load(good, allow_pickle=False) as z:
            arrays0 = {k: z[k] for k in z.files if k not in ("schema", "metadata")}
            metadata0 = json.loads(str(z["metadata"]))
        path = study / "sub-01_task-A_run-2.npz"
        for _ in range(cases):
            arrays = {k: np.array(v, dtype=float, copy=True) for k, v in arrays0.items()}
            metadata = json.loads(json.dumps(metadata0))
            what, key = mutate_session(arrays, metadata, rng)
            _write_raw(path, arrays, {**metadata, "run": 2}, SCHEMA)
            try:
                wrong = _judge_case(path, key, study, tmp / "report")
            except Exception as e:   # noqa: BLE001 - a reader that raised anything else crashed
                out.crash(what, e)
                continue
            if wrong is not None:
                out.crash(what, RuntimeError(wrong))
            elif key is None:
                out.accepted += 1
            else:
                out.refused += 1
    return out
