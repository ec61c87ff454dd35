"""Fuzzing every door where data comes in: serial lines, task files, session files, arguments.

Each fuzzer feeds seeded random input to the real entry point and sorts the outcomes into
*accepted*, *refused* (the documented error: one line, naming the thing and the field) and
*crashed* (anything else: a bug). The test suite runs a short, time-bounded pass; the long
pass is ``python -m bullet_therapy.fuzz --cases 10000`` (see the README for the counts).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import random
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Outcome:
    """Counts of one fuzzer's run, and the first few crashes with their inputs."""

    door: str
    accepted: int = 0
    refused: int = 0
    crashed: int = 0
    crashes: list = field(default_factory=list)

    @property
    def tried(self):
        return self.accepted + self.refused + self.crashed

    def crash(self, what, exc):
        self.crashed += 1
        if len(self.crashes) < 5:
            self.crashes.append(f"{what!r:.200}: {type(exc).__name__}: {exc}")

    def __str__(self):
        return (f"{self.door:14s} {self.tried:7d} tried  {self.accepted:7d} accepted  "
                f"{self.refused:7d} refused  {self.crashed:3d} crashed")


def _one_line(message):
    return "\n" not in str(message) and str(message).strip() != ""


# -- serial lines -----------------------------------------------------------------------

def _random_line(rng, clock):
    clock[0] += 10
    kind = rng.random()
    if kind < 0.25:
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 120)))
    if kind < 0.45:
        return f"{rng.randint(-10**12, 10**12)},{rng.randint(-10**9, 10**9)}\r\n".encode()
    if kind < 0.6:
        return (",".join(str(rng.randint(-5, 2000)) for _ in range(rng.randint(0, 5))) + "\n").encode()
    if kind < 0.7:
        return b"9" * rng.randint(60, 5000) + b"\n"                     # overlong
    if kind < 0.8:
        return f"{rng.random() * 1e6},{rng.random() * 2000}\n".encode()  # floats, not integers
    return f"{clock[0]},{rng.randint(0, 1023)}\r\n".encode()                 # valid, on time


def fuzz_serial(cases, seed=0):
    """Random, overlong, mis-fielded, huge, negative and flooded lines into the line parser."""
    from .potentiometer import LineParser

    rng = random.Random(seed)
    out = Outcome("serial lines")
    parser = LineParser()
    clock = [0]
    for _ in range(cases):
        line = _random_line(rng, clock)
        try:
            readings = parser.feed(line)
            for t_ms, adc in readings:
                if not (0 <= adc <= 1023):
                    raise AssertionError(f"reading out of range: {adc}")
            out.accepted += bool(readings)
            out.refused += not readings
        except Exception as e:   # noqa: BLE001 (anything but a count is a crash)
            out.crash(line, e)
    return out


# -- task files -------------------------------------------------------------------------

_GOOD_TASK = {"name": "fz", "start_deg": [0, 0, 90], "waypoints_deg": [[0, 10, 90], [0, 20, 100]],
              "speed_deg_s": 3.0, "clouds": [{"center_deg": [0, 10, 90], "intensity": 0.5},
                                             {"center_deg": [0, 20, 95], "intensity": 0.8,
                                              "sigma_deg": [15, 6.25, 6.25]}]}

_JUNK = [None, True, -1, 0, 1e308, float("nan"), "x", [], {}, [1, 2], [0, 200, 90], [[0, 0]],
         {"min": [0, 0, 0]}, [{"center_deg": [0, 0], "intensity": 2}], -1e9, "A"]


def fuzz_tasks(cases, seed=0):
    """Mutated task definitions: wrong types, missing and unknown keys, out-of-range states."""
    from .tasks import Task, TaskError

    rng = random.Random(seed)
    out = Outcome("task files")
    for _ in range(cases):
        data = json.loads(json.dumps(_GOOD_TASK))
        for _ in range(rng.randint(1, 3)):
            key = rng.choice(list(_GOOD_TASK) + ["rom_deg", "familiarisation", "junk"])
            r = rng.random()
            if r < 0.2:
                data.pop(key, None)
            elif r < 0.8:
                data[key] = copy.deepcopy(rng.choice(_JUNK))
            elif key == "clouds" and isinstance(data.get(key), list) and data[key] \
                    and isinstance(data[key][-1], dict) and rng.random() < 0.5:
                # one field of a cloud: its centre, intensity or own widths
                field = rng.choice(["center_deg", "intensity", "sigma_deg"])
                data[key][-1][field] = copy.deepcopy(rng.choice(
                    _JUNK + [[rng.uniform(-300, 300) for _ in range(3)]]))
            elif key in data and isinstance(data[key], list) and data[key]:
                inner = data[key]
                i = rng.randrange(len(inner))
                inner[i] = copy.deepcopy(rng.choice(_JUNK + [[rng.uniform(-300, 300) for _ in range(3)]]))
        try:
            Task.from_dict(data, source="fuzz.json")
            out.accepted += 1
        except TaskError as e:
            if _one_line(e) and str(e).startswith("fuzz.json: "):
                out.refused += 1
            else:
                out.crash(data, e)
        except Exception as e:   # noqa: BLE001
            out.crash(data, e)
    return out


# -- session files ----------------------------------------------------------------------

def _sample_session(path):
    from .session_file import empty_arrays, example_metadata, write_session

    ax = (np.arange(-90, 91, 30.0), np.arange(-20, 161, 30.0), np.arange(0, 145, 30.0))
    arrays = empty_arrays(*ax, n=50)
    arrays["t"] = np.arange(50) * 0.01
    arrays["intensity"] = np.linspace(0, 1, 50)
    arrays["alpha_hat_deg"] = np.zeros((50, 3))
    return write_session(path, arrays, example_metadata(participant="01", task="A", run=1))


def _corrupt(good, rng):
    r = rng.random()
    if r < 0.25:
        data = bytearray(good)
        for _ in range(rng.randint(1, 20)):
            data[rng.randrange(len(data))] = rng.getrandbits(8)
        return bytes(data)
    if r < 0.45:
        return good[: rng.randrange(len(good))]
    if r < 0.55:
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 2000)))
    # Rebuild the archive with one member changed: missing, mis-shaped, wrong type, pickled.
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        members = {n: z.read(n) for n in z.namelist()}
    victim = rng.choice(sorted(members))
    choice = rng.random()
    if choice < 0.3:
        del members[victim]
    else:
        buf = io.BytesIO()
        value = rng.choice([np.zeros((2, 2)), np.array(["x"]), np.array([{"a": 1}], dtype=object),
                            np.array(3.0), np.zeros(7, dtype=bool), np.array("bullet_therapy.session/9")])
        np.save(buf, value, allow_pickle=True)
        members[victim] = buf.getvalue()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    return buf.getvalue()


def fuzz_session_files(cases, seed=0):
    """Truncated, bit-flipped, random, member-swapped and pickled session files."""
    from .session_file import SessionFileError, read_session

    rng = random.Random(seed)
    out = Outcome("session files")
    with tempfile.TemporaryDirectory() as tmp:
        good = Path(_sample_session(Path(tmp) / "good.npz")).read_bytes()
        path = Path(tmp) / "sub-01_task-A_run-2.npz"
        for _ in range(cases):
            path.write_bytes(_corrupt(good, rng))
            try:
                read_session(path)
                out.accepted += 1
            except SessionFileError as e:
                if _one_line(e) and str(path) in str(e):
                    out.refused += 1
                else:
                    out.crash("file", e)
            except Exception as e:   # noqa: BLE001
                out.crash("file", e)
    return out


# -- command-line arguments ---------------------------------------------------------------

_WORDS = ["gui", "trial", "study", "analyze", "replay", "recover", "calibrate", "export",
          "--headless", "--task", "--input", "--audio", "--side", "--participant", "--run", "--seed",
          "--duration", "--t-s", "--realtime", "--discomfort-stop", "--hold-timeout", "--rom",
          "--out", "--participants", "--repetitions", "--tasks", "--jobs", "--csv", "--autostart",
          "A", "B", "free", "fam", "nope.json", "sim", "keyboard", "serial:", "serial:auto", "left",
          "middle", "0", "-1", "1e9", "nan", "x", "SE<=110", "SE<<3", "", "--", "-h"]


def fuzz_arguments(cases, seed=0):
    """Random argument lists through the real `cli.main`; the commands that would run a
    trial or open a window are replaced by a no-op after parsing (the parse is what is fuzzed)."""
    from . import cli

    rng = random.Random(seed)
    out = Outcome("arguments")
    saved = dict(cli.HANDLERS)
    for name in ("gui", "trial", "study", "replay", "calibrate"):
        cli.HANDLERS[name] = lambda args: 0
    try:
        for _ in range(cases):
            argv = [rng.choice(_WORDS) for _ in range(rng.randint(0, 6))]
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    status = cli.main(argv)
            except SystemExit as e:          # --help
                status = e.code or 0
            except Exception as e:   # noqa: BLE001
                out.crash(argv, e)
                continue
            text = err.getvalue().strip()
            if status == 0:
                out.accepted += 1
            elif status == 2 and _one_line(text) and "Traceback" not in text:
                out.refused += 1
            else:
                out.crash(argv, RuntimeError(f"exit {status}: {text[:200]}"))
    finally:
        cli.HANDLERS.clear()
        cli.HANDLERS.update(saved)
    return out


FUZZERS = {"serial": fuzz_serial, "tasks": fuzz_tasks, "sessions": fuzz_session_files,
           "arguments": fuzz_arguments}


def main(argv=None):
    ap = argparse.ArgumentParser(description="Fuzz every door where data comes in.")
    ap.add_argument("--cases", type=int, default=10000, help="cases per door (default 10000)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    crashed = 0
    for name, fuzzer in FUZZERS.items():
        n = a.cases if name != "sessions" else max(1, a.cases // 10)
        t0 = time.perf_counter()
        o = fuzzer(n, a.seed)
        print(f"{o}  {time.perf_counter() - t0:6.1f} s")
        for c in o.crashes:
            print("   crash:", c)
        crashed += o.crashed
    return 1 if crashed else 0


if __name__ == "__main__":
    sys.exit(main())
