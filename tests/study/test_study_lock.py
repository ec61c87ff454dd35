"""One writer per study folder (issue 21, item 1), with real processes, real signals and real
`fcntl` locks: two studies on one folder, a `kill -9` of the holder then `recover`, Ctrl+C on
`--jobs 2`, a trial and the GUI protocol writing into a study folder."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from study_helpers import ROOT, TINY, lock_info, run, start, wait_for

from bullet_therapy.errors import BadInput
from bullet_therapy.storage.session_file import read_session
from bullet_therapy.study.manifest import read_manifest
from bullet_therapy.trial_end import ended_by

pytestmark = [pytest.mark.sim, pytest.mark.cli]

@pytest.fixture
def tiny(tmp_path):
    task = tmp_path / "tiny.json"
    task.write_text(json.dumps(TINY))
    return str(task)


def study_args(out, task, *more):
    return ("study", "--participants", "1", "--repetitions", "2", "--tasks", task, "--out", str(out),
            "--seed", "5", *more)


def npz_names(out):
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz"))


PLANNED = ["sub-01/sub-01_task-fam_run-1.npz", "sub-01/sub-01_task-tiny_run-1.npz",
           "sub-01/sub-01_task-tiny_run-2.npz"]


def test_a_second_study_and_a_trial_are_refused_while_one_runs(tmp_path, tiny):
    out = tmp_path / "study"
    first = start(*study_args(out, tiny))
    try:
        info = wait_for(lambda: (lock_info(out) or {}).get("pid") == first.pid and lock_info(out), proc=first)
        assert info["host"] == socket.gethostname() and info["by"] == "study"
        # a journal is being written: the second comes while a trial runs
        wait_for(lambda: list(out.rglob("*.journal")), proc=first)
        second = run(*study_args(out, tiny))
        trial = run("trial", "--headless", "--task", tiny, "--out", str(out / "sub-01"))
        assert first.poll() is None, "the first study ended before the others tried"
    finally:
        out_1, err_1 = first.communicate(timeout=120)
    for r in (second, trial):
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        assert f"PID {first.pid} on {socket.gethostname()} since {info['since']} (study)" in lines[0]
    assert first.returncode == 0, err_1
    # nothing lost, no stray run-3: exactly the planned files, each read back, the trial's none
    assert npz_names(out) == PLANNED
    assert not [p for p in out.rglob("*") if p.name.endswith((".journal", ".broken"))]
    for rel in PLANNED:
        assert ended_by(read_session(out / rel).metadata) == "path_end"
    trials = read_manifest(out)["trials"]
    assert sorted(trials) == PLANNED and all(e["status"] == "done" for e in trials.values())
    assert (out / ".lock").read_text() == "released\n"
    # once it is free, a trial into the study folder is not refused for being unplanned
    r = run("trial", "--headless", "--task", tiny, "--out", str(out / "sub-01"))
    assert r.returncode == 0, r.stderr
    assert (out / "sub-01" / "sub-01_task-tiny_run-3.npz").exists()
    assert (out / ".lock").read_text() == "released\n"
    # and the study, resumed, keeps it and all of its own
    r = run(*study_args(out, tiny))
    assert r.returncode == 0 and "(0 run, 3 kept)" in r.stdout, r.stderr
    assert "moved" not in r.stderr and len(npz_names(out)) == 4


def test_kill_9_of_the_holder_then_recover_then_a_new_study_takes_over(tmp_path, tiny):
    out = tmp_path / "study"
    first = start(*study_args(out, tiny))
    journal = out / "sub-01" / "sub-01_task-fam_run-1.journal"
    wait_for(lambda: journal.exists() and journal.stat().st_size > 20000, proc=first)
    first.send_signal(signal.SIGKILL)
    first.wait()
    dead = first.pid
    assert lock_info(out)["pid"] == dead                     # the lock file still names it
    r = run("recover", str(out))
    assert r.returncode == 0, r.stderr
    recovered = out / "sub-01" / "sub-01_task-fam_run-1.npz"
    assert r.stdout.strip() == str(recovered) and not journal.exists()
    s = read_session(recovered)
    assert s.metadata["recovered"] is True and ended_by(s.metadata) == "fault" and s.n_samples > 100
    assert lock_info(out)["pid"] == dead                     # recover left the last writer's trace
    r = run(*study_args(out, tiny))
    assert r.returncode == 0, r.stderr
    took = [line for line in r.stderr.splitlines() if "took over" in line]
    assert len(took) == 1 and f"PID {dead} on {socket.gethostname()}" in took[0] and "gone" in took[0]
    # the crashed trial is set aside (never deleted) and run again; the rest as planned
    aside = out / "sub-01" / "sub-01_task-fam_run-1.npz.interrupted"
    assert aside.exists() and read_session(aside).metadata["recovered"] is True
    assert npz_names(out) == PLANNED and "(3 run, 0 kept)" in r.stdout
    assert all(ended_by(read_session(out / rel).metadata) == "path_end" for rel in PLANNED)


def test_ctrl_c_with_two_jobs_starts_no_queued_trial_and_resume_keeps_every_good_file(tmp_path, tiny):
    out = tmp_path / "study"
    args = ("study", "--participants", "2", "--repetitions", "1", "--tasks", tiny, "--out", str(out),
            "--seed", "2", "--jobs", "2")
    proc = start(*args, group=True)
    wait_for(lambda: len(list(out.rglob("*.journal"))) >= 2, timeout=90, proc=proc)
    time.sleep(0.5)
    signalled = time.time()
    os.killpg(proc.pid, signal.SIGINT)                      # Ctrl+C: the study and its workers
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "SIGINT: stopped handing out trials" in err and "Traceback" not in err
    files = npz_names(out)
    endings = {rel: ended_by(read_session(out / rel).metadata) for rel in files}
    cut = [rel for rel, e in endings.items() if e == "signal"]
    assert 1 <= len(cut) <= 2, endings                      # the trials that were running
    for rel in files:                                       # no trial started after the signal
        if endings[rel] != "signal":
            assert (out / rel).stat().st_mtime < signalled + 0.5, (rel, endings)
    assert not list(out.rglob("*.journal"))
    log = read_manifest(out)["trials"]
    assert {rel for rel in cut} <= {f for f, e in log.items() if e["status"] == "interrupted"}
    good = {rel: (out / rel).read_bytes() for rel in files if endings[rel] != "signal"}

    r = run(*args)
    assert r.returncode == 0, r.stderr
    assert not list(out.rglob("*.broken"))                  # a good file is never called broken
    assert sorted(p.name for p in out.rglob("*.interrupted")) == sorted(Path(c).name + ".interrupted"
                                                                          for c in cut)
    for rel, data in good.items():
        assert (out / rel).read_bytes() == data             # kept as it was
    assert len(npz_names(out)) == 4 and f"({4 - len(good)} run, {len(good)} kept)" in r.stdout
    assert all(ended_by(read_session(p).metadata) == "path_end" for p in out.rglob("*.npz"))


def _hold_lock(root):
    """Another process holding ``root``'s lock (real fcntl), until killed."""
    code = ("import sys, time; from bullet_therapy.storage.study_lock import acquire; "
            f"lock = acquire({str(root)!r}, 'holder'); print('held', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_the_gui_protocol_takes_the_study_folders_lock(tmp_path):
    from bullet_therapy.gui.protocol import Protocol
    from bullet_therapy.storage.study_lock import LOCK_NAME

    out = tmp_path / "study"
    out.mkdir()
    (out / "study.json").write_text("{}")
    holder = _hold_lock(out)
    try:
        with pytest.raises(BadInput, match=f"PID {holder.pid} on .* \\(holder\\)"):
            Protocol("01", out, ("A",), repetitions=1)
    finally:
        holder.kill()
        holder.wait()
    p = Protocol("01", out, ("A",), repetitions=1)          # the holder is gone: taken over
    # (not read from the file here: closing any descriptor of it would drop this process's lock)
    assert p.lock().info["pid"] == os.getpid() and "GUI protocol" in p.lock().info["by"]
    r = run("study", "--participants", "1", "--repetitions", "1", "--tasks", "A", "--out", str(out))
    assert r.returncode == 2 and f"PID {os.getpid()}" in r.stderr and len(r.stderr.splitlines()) == 1
    p.close()
    assert (out / LOCK_NAME).read_text() == "released\n"
    # the operator window drops a protocol that ended (self.protocol = None): the lock goes too
    p = Protocol("01", out, ("A",), repetitions=1)
    del p
    assert (out / LOCK_NAME).read_text() == "released\n"
    # outside a study folder there is no lock to take
    Protocol("01", tmp_path / "plain", ("A",), repetitions=1).close()
    assert not (tmp_path / "plain" / LOCK_NAME).exists()


def test_recover_refuses_a_journal_a_live_trial_writes(tmp_path):
    from bullet_therapy.trials.journal import JournalError, recover

    code = ("import time; from bullet_therapy.trials.journal import Journal; "
            f"j = Journal.create({str(tmp_path)!r}, '01', 'A', {{'n_columns': 1}}, 1); "
            "print(j.path, flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        path = Path(p.stdout.readline().strip())
        with pytest.raises(JournalError, match="a running trial still writes it"):
            recover(path)
        assert path.exists()
    finally:
        p.kill()
        p.wait()


def test_a_save_never_unlinks_a_journal_it_does_not_hold(tmp_path):
    from bullet_therapy.trials.journal import Journal

    j = Journal.create(tmp_path, "01", "A", {"n_columns": 1}, 1)
    mine = j.path
    os.rename(mine, tmp_path / "set-aside")                 # someone moved it ...
    mine.write_bytes(b"another writer's journal")           # ... and another took the name
    j.close(remove=True)
    assert mine.read_bytes() == b"another writer's journal"
    assert (tmp_path / "set-aside").exists()
    j = Journal.create(tmp_path, "01", "A", {"n_columns": 1}, 1, run=9)
    j.close(remove=True)                                    # its own: removed
    assert not j.path.exists()


def test_network_file_systems_are_recognised():
    from bullet_therapy.storage.study_lock import NETWORK_FILESYSTEMS, filesystem_type

    mounts = ("/dev/sda1 / ext4 rw 0 0\n"
              "server:/export /mnt/lab nfs4 rw,relatime 0 0\n"
              "//nas/share /mnt/lab/smb cifs rw 0 0\n"
              "me@host:/data /home/me/remote\\040data fuse.sshfs rw 0 0\n")
    assert filesystem_type("/mnt/lab/study", mounts) == "nfs4"
    assert filesystem_type("/mnt/lab/smb/x", mounts) == "cifs"
    assert filesystem_type("/mnt/laboratory", mounts) == "ext4"         # a prefix is not a mount
    assert filesystem_type("/home/me/remote data/s", mounts) == "fuse.sshfs"
    assert {"nfs4", "cifs", "fuse.sshfs", "9p"} <= set(NETWORK_FILESYSTEMS)


def test_a_folder_on_a_network_file_system_is_refused(tmp_path):
    from bullet_therapy.storage.study_lock import NetworkFolder, check_local

    real = os.path.realpath(tmp_path)
    check_local(tmp_path)                                   # this machine's own disk: fine
    with pytest.raises(NetworkFolder, match=r"network file system \(nfs4\).*use a local folder"):
        check_local(tmp_path, f"/dev/sda1 / ext4 rw 0 0\nserver:/x {real} nfs4 rw 0 0\n")


def test_a_trial_taking_over_a_gone_writers_lock_says_so_in_one_line(tmp_path):
    """A study folder whose lock names a process that is gone (DESIGN.md section 7): a trial
    writing into it takes the lock over and says so, once, on stderr; its data is saved."""
    study = tmp_path / "study"
    study.mkdir()
    (study / "study.json").write_text("{}")
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()                                  # a PID that no process has now
    (study / ".lock").write_text(json.dumps({"pid": gone.pid, "host": socket.gethostname(),
                                             "since": "2026-01-01T00:00:00+00:00", "by": "study"}) + "\n")
    task = tmp_path / "tiny.json"
    task.write_text(json.dumps(TINY))
    r = run("trial", "--headless", "--task", str(task), "--audio", "none", "--out", str(study / "sub-01"))
    assert r.returncode == 0, r.stderr
    said = [line for line in r.stderr.splitlines() if "took over" in line]
    assert len(said) == 1 and f"PID {gone.pid}" in said[0] and "a process that is gone" in said[0], r.stderr
    assert len(list((study / "sub-01").glob("*.npz"))) == 1
    assert (study / ".lock").read_text() == "released\n"
