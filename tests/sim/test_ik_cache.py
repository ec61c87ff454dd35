"""Deterministic IK remembered (`reachability.remembered`) and kept on disk (`bullet_therapy.sim.ik_cache`):
every field an answer depends on is in its key (changing it misses), a corrupt or unwritable
cache only costs time, and a trial run from a warm cache is bit for bit the trial run without
one."""

import dataclasses
import json

import numpy as np
import pytest

from bullet_therapy.sim import ik_cache
from bullet_therapy import reachability
from bullet_therapy.sim.ik_cache import DISK
from bullet_therapy.reachability import Placement, check_path
from bullet_therapy.shoulder import BraceTie

pytestmark = [pytest.mark.sim]

PATH = np.array([[0.0, 40.0, 90.0], [0.0, 43.0, 90.0]])
BASE = {"path_deg": PATH, "side": "left", "placement": Placement.default("left"), "tie": BraceTie(),
        "upper_arm_m": 0.34, "margin_deg": 5.0, "q_start": None, "max_step_deg": 1.0, "candidates": 8}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder of this test's own, nothing in this process's memory."""
    d = tmp_path / "cache"
    monkeypatch.setenv(ik_cache.ENV, str(d))
    reachability.clear_memory()
    reachability.COUNTS.clear()
    yield d
    reachability.clear_memory()


def counts(kind):
    return tuple(reachability.COUNTS.get(kind, [0, 0]))


def ask(**changes):
    """check_path with the world's store, the disk."""
    args = dict(BASE, **changes)
    return check_path(args.pop("path_deg"), store=DISK, **args)


def test_the_second_question_is_read_from_disk_and_is_the_same_answer(cache):
    first = ask()
    assert counts("check_path") == (0, 1) and len(list(cache.glob("check_path-*.npz"))) == 1
    reachability.clear_memory()           # a new process: only the disk knows
    again = ask()
    assert counts("check_path") == (1, 1)
    assert again.tobytes() == first.tobytes()
    again[0, 0] += 1.0                # the caller's copy: the cache keeps its own
    assert ask().tobytes() == first.tobytes()


FIELD_CHANGES = {
    "task path": {"path_deg": PATH + [0.0, 0.0, 1.0]},
    "side": {"side": "right", "placement": None},
    "placement (GH centre: nominal, offset or fitted)": {"placement": Placement.default("left").shifted(dx=0.002)},
    "placement (facing)": {"placement": dataclasses.replace(Placement.default("left"), facing_deg=-88.0)},
    "brace mounting angle": {"tie": BraceTie(mount_deg=3.0)},
    "brace offset": {"tie": BraceTie(offset_m=(0.0, 0.0, 0.01))},
    "arm length": {"upper_arm_m": 0.33},
    "joint margin": {"margin_deg": 4.0},
    "start posture": "the first answer's start, 1e-6 rad off",
    "path resolution": {"max_step_deg": 0.5},
    "branch candidates": {"candidates": 2},
}


@pytest.mark.parametrize("field", sorted(FIELD_CHANGES))
def test_changing_any_key_field_of_a_path_misses(cache, field):
    q = ask()
    change = FIELD_CHANGES[field]
    if field == "start posture":
        change = {"q_start": q[0] + 1e-6}
    before = counts("check_path")
    ask(**change)
    assert counts("check_path") == (before[0], before[1] + 1), field


def test_rom_limits_reach_the_key_through_the_path_they_shape(cache):
    """The operator's range of motion decides which path is checked (the calibration motion
    stays inside it): a narrower range is another path, so another key."""
    from bullet_therapy.gh_calibration import calibration_waypoints

    wide = calibration_waypoints([0, 0, 90], rom_lo=[-90, -20, 0], rom_hi=[90, 130, 180])
    narrow = calibration_waypoints([0, 0, 90], rom_lo=[-90, -5, 0], rom_hi=[90, 130, 180])
    assert not np.array_equal(wide, narrow)
    ask(path_deg=wide)
    ask(path_deg=narrow)
    assert counts("check_path") == (0, 2)


def test_a_changed_robot_model_or_ik_misses(cache, monkeypatch):
    ask()
    real = ik_cache._source

    def edited(name):
        src = real(name)
        return src.replace(b"170.0, 120.0, 170.0", b"169.0, 120.0, 170.0") if name == "iiwa.py" else src

    monkeypatch.setattr(ik_cache, "_source", edited)
    monkeypatch.setattr(ik_cache, "_FINGERPRINT", None)
    assert edited("iiwa.py") != real("iiwa.py")       # the edit hit the joint limits
    reachability.clear_memory()                       # the edited code runs in a new process
    before = counts("check_path")
    ask()
    assert counts("check_path") == (before[0], before[1] + 1)
    monkeypatch.setattr(ik_cache, "_source", real)    # and the unedited code finds its own again
    monkeypatch.setattr(ik_cache, "_FINGERPRINT", None)
    reachability.clear_memory()
    ask()
    assert counts("check_path") == (before[0] + 1, before[1] + 1)


def test_the_start_pose_is_solved_once_and_follows_the_true_arm(cache):
    """A world solves its start pose's restarts for the pose the robot assumes (the question
    check_path asks first, so a process asks it once) and reaches the true arm, wherever a GH
    offset or a brace mounting error puts it, by a seeded IK from there: never cached, so a
    true geometry can never read another's answer. A changed nominal placement misses."""
    from bullet_therapy.sim.world import HumanArm, TherapyWorld

    def start_q(**kw):
        with TherapyWorld(side="left", **kw) as w:
            return w.joint_positions(), w.brace_error()

    q_nominal, _ = start_q()
    assert counts("ik_restarts") == (0, 1)
    ask(path_deg=[[0.0, 0.0, 90.0], [0.0, 2.0, 90.0]])      # a path from the same start pose
    assert counts("ik_restarts") == (1, 1)
    for kw in ({"human": HumanArm.with_elbow_distance(gh_offset_m=(0.02, 0.0, 0.0))},
               {"true_tie": BraceTie(mount_deg=3.0)}):
        q, (err_mm, err_deg) = start_q(**kw)
        assert np.max(np.abs(q - q_nominal)) > 1e-3          # the robot went where the true arm is
        assert err_mm < 0.5 and err_deg < 0.05, kw            # and the brace is tied without strain
    assert counts("ik_restarts") == (3, 1)
    start_q(placement=Placement.default("left").shifted(dy=0.01))
    assert counts("ik_restarts") == (3, 2)


def test_a_fitted_centre_checks_the_path_anew(cache):
    from bullet_therapy.sim.world import TherapyWorld

    with TherapyWorld(side="left") as w:
        w.check_path(PATH)
        before = counts("check_path")
        w.set_gh_center(w.gh_center_m + [0.0, 0.0, 0.01])    # a fitted centre: the path is checked anew
        w.check_path(PATH)
        w.set_gh_center(w.gh_center_m + [0.0, 0.0, 0.01])
        w.check_path(PATH)
    assert counts("check_path") == (before[0], before[1] + 2)


def test_a_corrupt_entry_is_computed_again_and_an_unwritable_folder_is_not_used(cache, tmp_path, monkeypatch):
    first = ask()
    (entry,) = cache.glob("check_path-*.npz")
    entry.write_bytes(b"not an npz")
    reachability.clear_memory()
    assert ask().tobytes() == first.tobytes()
    assert counts("check_path") == (0, 2)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    monkeypatch.setenv(ik_cache.ENV, str(blocker / "cache"))     # below a file: cannot be made
    reachability.clear_memory()
    assert ask().tobytes() == first.tobytes()
    monkeypatch.setenv(ik_cache.ENV, "off")
    reachability.clear_memory()
    assert ik_cache.cache_dir() is None and ask().tobytes() == first.tobytes()


def _trial_arrays(out, task):
    from bullet_therapy.trials.trial import Trial, TrialSpec

    trial = Trial.open(TrialSpec(task=str(task), out=str(out), audio="none", seed=5))
    try:
        trial.begin()
        trial.run()
        arrays, _ = trial.loop.result()
    finally:
        trial.close()
    return arrays


def test_a_trial_from_a_warm_cache_is_bit_for_bit_the_uncached_trial(cache, tmp_path, monkeypatch):
    task = tmp_path / "short.json"
    task.write_text(json.dumps({"name": "short", "start_deg": [0, 40, 90], "speed_deg_s": 8.0,
                                "waypoints_deg": [[0, 40, 90], [0, 44, 90], [5, 44, 95]],
                                "clouds": [{"center_deg": [0, 42, 90], "intensity": 0.8}]}))
    monkeypatch.setenv(ik_cache.ENV, "off")
    uncached = _trial_arrays(tmp_path / "off", task)
    assert counts("ik_restarts")[0] == 0 and counts("check_path")[0] == 0
    monkeypatch.setenv(ik_cache.ENV, str(cache))
    reachability.clear_memory()
    _trial_arrays(tmp_path / "cold", task)                    # fills the folder
    reachability.clear_memory()
    reachability.COUNTS.clear()
    warm = _trial_arrays(tmp_path / "warm", task)
    assert counts("ik_restarts") == (1, 0) and counts("check_path") == (1, 0)   # nothing solved
    assert sorted(warm) == sorted(uncached)
    for k in uncached:
        assert np.asarray(warm[k]).tobytes() == np.asarray(uncached[k]).tobytes(), k
