"""A study's plan: every trial in running order, with its file name and seed.

Per participant: a familiarisation trial (task ``fam``), then every task K times, in the order
given. Each trial's seed is derived from ``(--seed, participant, task, repetition)``
(`trial_seed`), so a study is reproducible trial by trial, whatever ``--jobs`` and whatever was
resumed. Per simulated patient the same, then each task's calibrated twins (run
`CALIBRATED_RUN_OFFSET` + k, the raw trial's seed), the seeds from `patient_trial_seed`.
`plan_participant` is also the GUI protocol's plan (`bullet_therapy.gui.protocol`): a study
made in the GUI has the headless study's file names and seeds.
"""

from __future__ import annotations

import hashlib
import zlib
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..participant import trial_seed
from ..patient import COHORT
from ..storage.session_file import session_path
from .spec import CALIBRATED_RUN_OFFSET, FAMILIARISATION, PATIENTS_DIR, PlannedTrial

__all__ = ["trial_seed", "task_sha256", "load_tasks", "id_width", "plan_participant", "plan_study",
           "patient_trial_seed", "study_patients", "plan_patients"]


def task_sha256(task):
    """Of the task file's text (a built-in task without a file: of its definition)."""
    try:
        text = Path(task.source).read_bytes()
    except OSError:
        text = repr((task.name, task.clouds, task.waypoints_deg.tolist())).encode()
    return hashlib.sha256(text).hexdigest()


def load_tasks(spec):
    """The study's tasks from ``--tasks`` (comma-separated), validated, in order: a list of
    ``(name, Task)``."""
    from ..tasks import load_task

    names = [n.strip() for n in str(spec).split(",") if n.strip()]
    if not names:
        raise UsageError("bullet-therapy study: --tasks: expected a comma-separated list such as A,B,C")
    tasks, labels = [], {}
    for name in names:
        if name == FAMILIARISATION:
            raise UsageError("bullet-therapy study: --tasks: fam (familiarisation) always runs first "
                             "by itself; list only the tasks (e.g. A,B,C)")
        task = load_task(name)       # TaskError (BadInput) names the file and the field
        if task.familiarisation is not None:
            raise UsageError(f"bullet-therapy study: --tasks: {name} is a familiarisation task; it runs "
                             "first by itself")
        if task.label.lower() in labels:
            raise UsageError(f"bullet-therapy study: --tasks: {name} and {labels[task.label.lower()]} "
                             f"both name their files task-{task.label}")
        labels[task.label.lower()] = name
        tasks.append((name, task))
    return tasks


def id_width(n, manifest=None):
    """How many digits a participant id has: 2, or more for more people (or an old plan's)."""
    width = max(2, len(str(int(n))))
    if manifest:
        ids = list(manifest.get("participants", {}))
        if ids:
            width = max(width, max(len(i) for i in ids))
    return width


def _rel_path(pid, label, run):
    return f"sub-{pid}/{session_path('.', pid, label, run).name}"


def plan_participant(pid, number, tasks, repetitions, seed, folder=Path("."), seeds=trial_seed, **common):
    """One participant's trials in running order: each of ``tasks`` (a list of ``(name, Task)``)
    ``repetitions`` times, a familiarisation task once. ``number`` drives the seeds
    (``seeds(seed, number, label, run)``); ``common``: `PlannedTrial` fields of them all."""
    plan = []
    for name, task in tasks:
        fam = task.familiarisation is not None
        k_max = 1 if fam else int(repetitions)
        sha = task_sha256(task)
        for run in range(1, k_max + 1):
            plan.append(PlannedTrial(pid, number, name, task.label, run, seeds(seed, number, task.label, run),
                                     _rel_path(pid, task.label, run), sha, len(plan) + 1, k_max, fam,
                                     Path(folder), **common))
    return plan


def plan_study(participants, repetitions, tasks, seed, width=None):
    """Every trial of a study in running order: per participant, familiarisation then each
    task ``repetitions`` times. ``tasks`` is a list of ``(name, Task)``; returns a list of
    `PlannedTrial` grouped by participant."""
    from ..tasks import load_task

    fam = [(FAMILIARISATION, load_task(FAMILIARISATION))]
    width = width or max(2, len(str(int(participants))))
    return [trial for k in range(1, int(participants) + 1)
            for trial in plan_participant(f"{k:0{width}d}", k, fam + list(tasks), repetitions, seed)]


def patient_trial_seed(study_seed, patient, task_label, repetition):
    """The seed of a simulated patient's trial (patient number ``patient``, 1-based): like
    `trial_seed`, from its own stream, so patient 1 and participant 1 never share a seed."""
    label = zlib.crc32(str(task_label).encode("utf-8"))
    ss = np.random.SeedSequence([int(study_seed), 0x9A71E47, int(patient), label, int(repetition)])
    return int(ss.generate_state(1)[0])


def study_patients(n, seed, tasks):
    """The ``n`` simulated patients of a study seeded ``seed`` running ``tasks`` (a list of
    ``(name, Task)``): `patient.COHORT` draws their clouds near the tasks' paths."""
    if int(n) < 1:
        return []
    points = np.concatenate([task.path(1.0) for _, task in tasks])
    return COHORT.patients(int(n), int(seed), points)


def plan_patients(patients, repetitions, tasks, seed):
    """Every trial of a study's simulated ``patients`` (`study_patients`) in running order:
    per patient, familiarisation, each task ``repetitions`` times, then each task's
    calibrated twins (run `CALIBRATED_RUN_OFFSET` + k, the raw trial's seed)."""
    from dataclasses import replace

    from ..tasks import load_task

    fam = [(FAMILIARISATION, load_task(FAMILIARISATION))]
    plan = []
    for k, patient in enumerate(patients, start=1):
        pid = patient.name
        own = plan_participant(pid, k, fam + list(tasks), repetitions, seed, seeds=patient_trial_seed,
                               patient=f"{PATIENTS_DIR}/{pid}.json")
        twins = [replace(s, run=CALIBRATED_RUN_OFFSET + s.run, index=len(own) + i,
                         rel_path=_rel_path(pid, s.label, CALIBRATED_RUN_OFFSET + s.run),
                         calibrate=True, twin_of=s.rel_path)
                 for i, s in enumerate((s for s in own if not s.familiarisation), start=1)]
        plan += own + twins
    return plan
