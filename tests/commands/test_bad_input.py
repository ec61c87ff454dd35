"""Bad input through the real command line: one line naming the thing and the field, exit 2,
no traceback, no hang, no memory blow-up (issue 12's doors, each a real subprocess)."""

import json
import os
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.storage.session_file import SessionFileError, example_metadata, read_session, write_session

from cli_helpers import cli, one_line_exit_2, spawn

pytestmark = [pytest.mark.cli]


@pytest.mark.parametrize("pid", ["日本", "", "a" * 300, "a b c", "sub-01", "x_y"])
def test_participant_ids_are_bids_labels_or_refused(tmp_path, pid):
    one_line_exit_2(cli("trial", "--headless", "--participant", pid, "--out", str(tmp_path)),
                    "--participant", "letters and digits")


def task_file(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


def good(**change):
    d = {"name": "t", "start_deg": [0, 0, 90], "waypoints_deg": [[0, 10, 90]], "speed_deg_s": 3,
         "clouds": []}
    d.update(change)
    return json.dumps(d)


@pytest.mark.parametrize("make, words", [
    (lambda d: task_file(d, "big.json", good().replace('"speed_deg_s": 3', '"speed_deg_s": ' + "9" * 5000)),
     ["big.json", "digits"]),
    (lambda d: task_file(d, "deep.json", "[" * 100000 + "]" * 100000), ["deep.json", "nested"]),
    (lambda d: task_file(d, "utf.json", b'{"name": "\xff\xfe"}'), ["utf.json", "UTF-8"]),
    (lambda d: task_file(d, "slow.json", good(speed_deg_s=1e-6)), ["slow.json", "speed_deg_s", "14400"]),
    (lambda d: task_file(d, "fast.json", good(speed_deg_s=40)), ["fast.json", "speed_deg_s", "25"]),
    (lambda d: task_file(d, "fam.json", good(waypoints_deg=[[0, 0, 90]], familiarisation={
        "explore_s": 1e9, "level_s": 6, "levels": [0.5]})), ["fam.json", "familiarisation"]),
    (lambda d: task_file(d, "huge.json", " " * (2 << 20)), ["huge.json", "bytes"]),
    (lambda d: "/dev/zero", ["/dev/zero", "device"]),
])
def test_bad_task_files_are_one_line(tmp_path, make, words):
    one_line_exit_2(cli("trial", "--headless", "--task", make(tmp_path), "--out", str(tmp_path / "o"),
                        timeout=60), *words)


def test_a_fifo_as_the_task_file_does_not_hang(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    one_line_exit_2(cli("trial", "--headless", "--task", str(fifo), "--out", str(tmp_path), timeout=30),
                    "pipe.json", "FIFO")


@pytest.mark.parametrize("argv, words", [
    (["--t-s", "0.0015"], ["--t-s", "1 ms"]),
    (["--task", "free", "--duration", "1e7"], ["--duration", "14400"]),
])
def test_bad_timing_is_refused_before_the_trial(tmp_path, argv, words):
    one_line_exit_2(cli("trial", "--headless", *argv, "--out", str(tmp_path)), *words)


def test_doors_that_need_a_window_say_so_without_one(tmp_path):
    no_display = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    one_line_exit_2(cli("gui", "--input", "keyboard", "--out", str(tmp_path), env=no_display),
                    "--input keyboard", "display")
    one_line_exit_2(cli("trial", "--headless", "--pybullet-gui", "--out", str(tmp_path), env=no_display),
                    "--pybullet-gui", "DISPLAY")
    s = tmp_path / "s.npz"
    write_session(s, _small_arrays(), example_metadata())
    one_line_exit_2(cli("replay", str(s), env={**no_display, "DISPLAY": ":97"}), "replay", "window")
    one_line_exit_2(cli("calibrate", "sim"), "serial:PORT")


def _small_arrays():
    from bullet_therapy.storage.session_file import empty_arrays

    a = empty_arrays([0.0, 4.0], [0.0, 4.0], [88.0, 92.0], 3)
    a["t"] = np.arange(3) * 0.01
    return a


def test_a_session_file_nested_too_deep_is_skipped_not_a_crash(tmp_path):
    good_path = write_session(tmp_path / "good.npz", _small_arrays(), example_metadata())
    with np.load(good_path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members["metadata"] = np.str_("[" * 100000 + "]" * 100000)
    bad = tmp_path / "deep.npz"
    with open(bad, "wb") as f:
        np.savez(f, **members)
    with pytest.raises(SessionFileError) as info:
        read_session(bad)
    assert info.value.key == "metadata" and "nested" in str(info.value)


def test_a_session_file_declaring_gigabytes_is_refused_before_inflating(tmp_path):
    bad = tmp_path / "bomb.npz"
    chunk = bytes(1 << 20)
    with zipfile.ZipFile(bad, "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("map.npy", "w", force_zip64=True) as f:
            for _ in range(600):                          # 600 MB of zeros, a few MB on disk
                f.write(chunk)
    assert bad.stat().st_size < 5 << 20
    with pytest.raises(SessionFileError, match="declares"):
        read_session(bad)


def test_crafted_journals_are_one_line_each(tmp_path):
    import struct

    from bullet_therapy.trials.journal import MAGIC

    def chunk(kind, payload):
        return struct.pack("<cI", kind, len(payload)) + payload

    cases = {
        "nohead": MAGIC,
        "nocols": MAGIC + chunk(b"H", json.dumps({"metadata": {}, "task": {}, "run": 1}).encode()),
        "zerocols": MAGIC + chunk(b"H", json.dumps({"metadata": {}, "task": {}, "run": 1,
                                                     "n_columns": 0}).encode()),
        "badtask": MAGIC + chunk(b"H", json.dumps({"metadata": {}, "task": [1], "run": 1,
                                                    "n_columns": 12}).encode()),
        "deep": MAGIC + chunk(b"H", ("[" * 100000 + "]" * 100000).encode()),
        "strings": MAGIC + chunk(b"H", json.dumps({"metadata": "x", "task": "y", "run": "z",
                                                    "n_columns": "12"}).encode()),
    }
    for name, data in cases.items():
        (tmp_path / f"sub-01_task-{name}_run-1.journal").write_bytes(data)
    r = cli("recover", str(tmp_path))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == len(cases)
    for name in cases:
        assert sum(f"task-{name}_" in line for line in lines) == 1


@pytest.mark.parametrize("command", ["study", "recover", "analyze", "trial", "export", "calibrate",
                                     "compare", "import-bids"])
def test_every_option_has_help_text(command):
    r = cli(command, "--help")
    assert r.returncode == 0
    # every option line of argparse's help has text after it (no bare "--out DIR")
    lines = r.stdout.splitlines()
    for k, line in enumerate(lines):
        s = line.strip()
        if s.startswith("-") and not s.startswith("-h"):
            opt_has_text = len(s.split("  ", 1)) > 1 and s.split("  ", 1)[1].strip()
            next_is_text = k + 1 < len(lines) and lines[k + 1].startswith(" " * 10)
            assert opt_has_text or next_is_text, f"{command}: {s}"


def test_a_board_silent_from_the_start_of_the_trial_stops_it(tmp_path, monkeypatch):
    """The board answers when its port opens, then sends nothing once the trial runs: the
    robot would hold for ever; instead the trial stops with one line naming the port, exit 2."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from fake_board import FakeBoard

    monkeypatch.setenv("BULLET_THERAPY_CONFIG", str(tmp_path / "config"))
    task = tmp_path / "t.json"           # a reference task: the robot holds on a silent input
    task.write_text(good(clouds=[{"center_deg": [0, 5, 90], "intensity": 0.5}]))
    board = FakeBoard(tmp_path, value=300)
    try:
        proc = spawn("trial", "--headless", "--task", str(task), "--input", f"serial:{board.path}", "--audio", "none",
                     "--out", str(tmp_path / "runs"),
                     env={**os.environ,
                                "BULLET_THERAPY_CONFIG": str(tmp_path / "config")})
        journal = tmp_path / "runs" / "sub-01_task-t_run-1.journal"
        end = time.monotonic() + 60
        while not journal.exists() and time.monotonic() < end:
            time.sleep(0.01)
        board.pause()                        # silent from (about) the start of the trial
        out, err = proc.communicate(timeout=90)
    finally:
        board.close()
    lines = err.strip().splitlines()
    assert proc.returncode == 2, err
    assert str(board.path) in lines[-1] and "no reading" in lines[-1] and "Traceback" not in err
    assert "lines_ok" in lines[-1]                                     # what was heard
    assert not list((tmp_path / "runs").glob("*.journal")) and not list((tmp_path / "runs").glob("*.npz"))
