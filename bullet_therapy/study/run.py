"""A whole simulated human-factors study (paper Sec. III-D): ``bullet-therapy study``.

For each simulated participant: a familiarisation trial (task ``fam``), then every task K
times, in the order given (the paper: A, B, C, 5 times each, easiest first). One session
file per trial, under ``DIR/sub-<id>/`` with BIDS-like names::

    DIR/study.json                         the plan (options, seeds, participants), written once
    DIR/study.jsonl                        one line per finished trial (`study_manifest`)
    DIR/.lock                              the one writer's lock (`study_lock`)
    DIR/sub-01/sub-01_task-fam_run-1.npz   familiarisation (gain and delay in its metadata)
    DIR/sub-01/sub-01_task-A_run-1.npz ... sub-01_task-C_run-5.npz

Participants are drawn from the calibrated population (`participant.Cohort`), each trial's
seed is derived from ``(--seed, participant, task, repetition)`` (`trial_seed`), so a study
is reproducible trial by trial, whatever ``--jobs`` and whatever was resumed.

Resuming: running the same command again keeps every trial whose file reads back
(`session_file.read_session`) and whose metadata is this very trial (participant, task, run,
seed, task definition, participant model or patient, calibration), whether or not the log
recorded it. A missing trial is run. A file that does not read back, or whose content is of
another trial than its name says, is set aside (``<name>.broken``, ``.broken-2``, ...) and the
trial redone; a trial that ended by a signal or a crash (`trial_end.needs_rerun`) is set aside
as ``<name>.interrupted`` and redone; one ended by a protective stop, a hold limit or a held
region is done (kept, never rerun). A valid trial of the right name that is not the planned
one (a ``trial --out DIR/sub-01`` that took a planned run) is kept where it is and the planned
trial is not run (said in one line). A changed trial option (``--seed``, ``--side``,
``--audio``, ``--calibrate-shoulder``, a task's definition, the participant model, the
patients) is refused before anything moves, naming it (exit 2). ``--redo`` runs every
planned trial again on purpose: the files there, ``study.json`` and ``study.jsonl`` are set
aside as ``<name>.redo`` (never deleted) and the study starts afresh with the options given.

The study folder has one writer (`study_lock`): the study holds ``DIR/.lock`` for its whole
run; a second study (or a ``trial --out`` into it) is refused while it runs. Ctrl+C or
SIGTERM stops handing out trials at once; the running ones end as an interrupted trial does
(saved, ``ended_by`` ``signal``), and the study exits 130 / 143. At most `MAX_PEOPLE`
participants and `MAX_PEOPLE` patients; the record on disk is `study_manifest`'s (the plan
``study.json`` plus one line per trial in ``study.jsonl``).

``--jobs J`` runs the trials in J processes (multiprocessing, spawn start method: each
process builds its own PyBullet worlds), handing out one trial at a time in the plan's order,
so that no process waits while another has trials left.

Simulated patients (``--patients N``, with or without ``--participants``): N patients drawn
by `patient.COHORT` ``.patients(N, seed, points of the study's tasks' paths)`` (fields,
response parameters and GH offsets from the distributions its docstring states), each written
as a patient file and listed with its parameters (and the cohort's distributions) in the
manifest. Per patient, under ``DIR/sub-P01/``: a familiarisation presented as felt discomfort
(its gain and delay are what the analysis corrects with), each task K times, and each task K
times again with ``--calibrate-shoulder``, the same patient and seed (the *calibrated twin*,
so that the GH calibration can be judged against the raw trial)::

    DIR/patients/P01.json                      the patient (a `--patient` file)
    DIR/sub-P01/sub-P01_task-fam_run-1.npz     familiarisation
    DIR/sub-P01/sub-P01_task-A_run-1.npz ...   raw trials, runs 1..K
    DIR/sub-P01/sub-P01_task-A_run-101.npz ... calibrated twins: run `CALIBRATED_RUN_OFFSET` + k

A twin is run 100 + k so that names stay BIDS-like, sort after the raw runs and do not move
when K changes; its metadata says what it is (``study.calibrated_twin`` true, ``study.twin_of``
the raw trial's path, and the trial seed is the raw trial's). A calibration that fails (exit 2
for a lone trial) does not stop the study: the twin is recorded as ``calibration_failed`` in
the manifest, without a file, and tried again on resume. A patient's trial seeds are
`patient_trial_seed`, another stream than the participants'.
"""

from __future__ import annotations

import hashlib
import json
import signal
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import EXIT_INTERNAL, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM, BadInput, UsageError
from ..storage.atomic import write_atomic
from ..participant import Cohort, participant_seed, trial_seed
from ..patient import COHORT
from ..commands.progress import ProgressBar
from ..storage.session_file import SessionFileError, read_session, session_path
from .manifest import (LOG_NAME, MANIFEST_NAME, MANIFEST_SCHEMA, OLD_SCHEMA, StudyLog, convert_old,
                             read_manifest, read_plan, set_aside, write_plan)
from .manifest import now as _now
from ..trial_end import ended_by, needs_rerun

__all__ = ["MANIFEST_NAME", "MANIFEST_SCHEMA", "StudySpec", "TrialSpec", "trial_seed", "plan_study",
           "plan_patients", "patient_trial_seed", "study_patients", "run_study", "read_manifest",
           "CALIBRATED_RUN_OFFSET", "MAX_PEOPLE", "check_existing"]

FAMILIARISATION = "fam"
#: A patient's calibrated twin of raw run k is run this + k (see the module docstring).
CALIBRATED_RUN_OFFSET = 100
PATIENTS_DIR = "patients"
#: The most participants, and the most patients, one study runs.
MAX_PEOPLE = 1000


# --------------------------------------------------------------------------- the plan

@dataclass(frozen=True)
class TrialSpec:
    """One planned trial of a study."""

    participant: str        # zero-padded id, e.g. "01"
    index: int              # participant number, 1-based
    task: str               # what --task is given (a built-in name or a path)
    label: str              # the task's label in file names
    repetition: int         # 1-based; also the file's run number
    seed: int
    task_sha256: str        # of the task file's text: a changed task is another trial
    rel_path: str           # file path relative to the study folder (POSIX)
    patient: str | None = None      # a simulated patient's file, relative to the study folder
    calibrate: bool = False         # a calibrated twin (--calibrate-shoulder)
    twin_of: str | None = None      # the twin's raw trial (rel_path)

    def to_dict(self):
        d = {"participant": self.participant, "index": self.index, "task": self.task,
             "label": self.label, "run": self.repetition, "seed": self.seed,
             "task_sha256": self.task_sha256}
        if self.patient is not None:
            d.update(patient=self.patient, calibrate_shoulder=self.calibrate, twin_of=self.twin_of)
        return d


def _task_text_hash(task):
    try:
        text = Path(task.source).read_bytes()
    except OSError:
        text = repr((task.name, task.clouds, task.waypoints_deg.tolist())).encode()
    return hashlib.sha256(text).hexdigest()


def _load_tasks(spec):
    """The study's tasks from ``--tasks`` (comma-separated), validated, in order."""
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


def _id_width(n, manifest=None):
    width = max(2, len(str(int(n))))
    if manifest:
        ids = list(manifest.get("participants", {}))
        if ids:
            width = max(width, max(len(i) for i in ids))
    return width


def plan_study(participants, repetitions, tasks, seed, width=None):
    """Every trial of a study in running order: per participant, familiarisation then each
    task ``repetitions`` times. ``tasks`` is a list of ``(name, Task)``; returns a list of
    `TrialSpec` grouped by participant."""
    from ..tasks import load_task

    fam = load_task(FAMILIARISATION)
    width = width or max(2, len(str(int(participants))))
    plan = []
    fam_hash = _task_text_hash(fam)
    hashes = {name: _task_text_hash(task) for name, task in tasks}
    for k in range(1, int(participants) + 1):
        pid = f"{k:0{width}d}"
        entries = [(FAMILIARISATION, fam.label, 1, fam_hash)]
        entries += [(name, task.label, r, hashes[name]) for name, task in tasks
                    for r in range(1, int(repetitions) + 1)]
        for name, label, rep, sha in entries:
            rel = f"sub-{pid}/{session_path('.', pid, label, rep).name}"
            plan.append(TrialSpec(pid, k, name, label, rep, trial_seed(seed, k, label, rep), sha, rel))
    return plan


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
    from ..tasks import load_task

    fam = load_task(FAMILIARISATION)
    fam_hash = _task_text_hash(fam)
    hashes = {name: _task_text_hash(task) for name, task in tasks}
    plan = []
    for k, patient in enumerate(patients, start=1):
        pid = patient.name
        pfile = f"{PATIENTS_DIR}/{pid}.json"

        def rel(label, run):
            return f"sub-{pid}/{session_path('.', pid, label, run).name}"

        plan.append(TrialSpec(pid, k, FAMILIARISATION, fam.label, 1,
                              patient_trial_seed(seed, k, fam.label, 1), fam_hash,
                              rel(fam.label, 1), patient=pfile))
        raw = [TrialSpec(pid, k, name, task.label, r, patient_trial_seed(seed, k, task.label, r),
                         hashes[name], rel(task.label, r), patient=pfile)
               for name, task in tasks for r in range(1, int(repetitions) + 1)]
        plan += raw
        plan += [TrialSpec(pid, k, s.task, s.label, CALIBRATED_RUN_OFFSET + s.repetition, s.seed,
                           s.task_sha256, rel(s.label, CALIBRATED_RUN_OFFSET + s.repetition),
                           patient=pfile, calibrate=True, twin_of=s.rel_path) for s in raw]
    return plan


# --------------------------------------------------------------------------- what is there

def check_existing(out_dir, spec, patient=None, calibrate=False, model=None):
    """What to do with a planned trial's file: ``(action, reason, session)``.

    ``keep`` (it reads back and is this very trial: of the simulated ``patient``, a patient
    dict, or the participant ``model``, a dict), ``missing``, ``broken`` (it does not read back,
    or its content is of another trial than its name: set aside), ``rerun`` (it ended by a
    signal or a crash: set aside), ``foreign`` (a valid trial of this name that is not the
    planned one: kept, the planned trial not run)."""
    path = Path(out_dir) / spec.rel_path
    if not path.exists():
        return "missing", "missing", None
    try:
        s = read_session(path)
    except SessionFileError as e:
        return "broken", f"unreadable ({e.reason})", None
    meta = s.metadata
    if (str(meta.get("participant")) != spec.participant or meta.get("task") != spec.label
            or meta.get("run") != spec.repetition):
        return "broken", (f"its content is another trial's (sub-{meta.get('participant')} task "
                          f"{meta.get('task')} run {meta.get('run')})"), s
    if needs_rerun(meta):
        return "rerun", f"it ended by {ended_by(meta)}", s
    study = meta.get("study") or {}
    if meta.get("seed") != spec.seed or study.get("task_sha256") != spec.task_sha256:
        return "foreign", "not the planned trial (another seed or task definition)", s
    if spec.patient is None:
        if bool(meta.get("gh_calibration")) != bool(calibrate):
            return "foreign", "calibrated otherwise (--calibrate-shoulder)", s
        if model is not None and meta.get("participant_model") != model:
            return "foreign", "another participant model", s
    elif meta.get("patient") != patient or bool(study.get("calibrated_twin")) != spec.calibrate:
        return "foreign", "another patient or calibration", s
    return "keep", "", s


# --------------------------------------------------------------------------- the command

def _resolve_study_audio(choice):
    if choice in ("none", "wav"):
        return choice
    if choice == "auto":
        return "none"
    raise UsageError(f"bullet-therapy study: --audio {choice}: a study runs faster than real time and "
                     "plays no live sound; use --audio wav (a track beside each file) or none")


@dataclass(frozen=True)
class StudySpec:
    """What a study is run with (``bullet-therapy study``'s options), built once by the CLI."""

    participants: int
    repetitions: int
    out: str
    tasks: str = "A,B,C"
    seed: int = 0
    audio: str = "none"
    side: str = "left"
    jobs: int = 1
    patients: int = 0
    calibrate_shoulder: bool = False    # the participants' trials (a patient's raw trials never are)
    redo: bool = False                  # run every planned trial again, the old files set aside


def _command_line(args):
    parts = ["bullet-therapy", "study", "--participants", str(args.participants), "--repetitions",
             str(args.repetitions), "--tasks", str(args.tasks), "--out", str(args.out), "--seed",
             str(args.seed), "--audio", str(args.audio), "--side", str(args.side), "--jobs", str(args.jobs)]
    if int(getattr(args, "patients", 0) or 0):
        parts[4:4] = ["--patients", str(args.patients)]
    if getattr(args, "calibrate_shoulder", False):
        parts.append("--calibrate-shoulder")
    if getattr(args, "redo", False):
        parts.append("--redo")
    return " ".join(parts)


def _check_usage(args):
    """The options, checked before anything touches the folder; returns them normalised."""
    n = int(args.participants or 0)
    n_patients = int(getattr(args, "patients", 0) or 0)
    k = int(args.repetitions)
    side = getattr(args, "side", "left") or "left"
    if n < 0 or n_patients < 0 or (n < 1 and n_patients < 1):
        raise UsageError("bullet-therapy study: --participants / --patients: give at least one participant "
                         "or patient (each a whole number >= 0)")
    for name, value in (("--participants", n), ("--patients", n_patients)):
        if value > MAX_PEOPLE:
            raise UsageError(f"bullet-therapy study: {name} {value}: at most {MAX_PEOPLE:,} in one study "
                             "(run larger cohorts as several studies, each in its own --out)")
    if k < 1:
        raise UsageError("bullet-therapy study: --repetitions must be >= 1")
    if n_patients and k >= CALIBRATED_RUN_OFFSET:
        raise UsageError(f"bullet-therapy study: --repetitions: at most {CALIBRATED_RUN_OFFSET - 1} with "
                         f"--patients (calibrated twins are runs {CALIBRATED_RUN_OFFSET + 1} and up)")
    if side not in ("left", "right"):
        raise UsageError(f"bullet-therapy study: --side: expected left or right, got {side!r}")
    audio = _resolve_study_audio(getattr(args, "audio", "none") or "none")
    return n, n_patients, k, side, audio


def _old_task_hashes(manifest):
    if "task_sha256" in manifest:
        return dict(manifest["task_sha256"])
    return {e.get("label"): e.get("task_sha256") for e in manifest.get("trials", {}).values()
            if isinstance(e, dict) and e.get("label")}


def _refuse_changes(out, manifest, options, hashes, models, patients):
    """A resume with a changed trial option is refused before anything moves, naming it."""
    old = manifest.get("options", {})
    how = "; use the same to resume it, --redo to run it again with the new one, or another --out"
    for key in ("seed", "side", "audio"):
        if key in old and old[key] != options[key]:
            raise UsageError(f"bullet-therapy study: {out} holds a study run with --{key} {old[key]}{how}")
    was = bool(old.get("calibrate_shoulder", False))
    if was != bool(options.get("calibrate_shoulder", False)):
        raise UsageError(f"bullet-therapy study: {out} holds a study run {'with' if was else 'without'} "
                         f"--calibrate-shoulder{how}")
    for label, sha in _old_task_hashes(manifest).items():
        if label in hashes and sha and hashes[label] != sha:
            raise UsageError(f"bullet-therapy study: --tasks: task {label}'s definition differs from the one "
                             f"{out} was run with{how}")
    version = manifest.get("version", "?")
    for pid, rec in manifest.get("participants", {}).items():
        if pid in models and rec.get("model") != models[pid]:
            raise UsageError(f"bullet-therapy study: {out}: participant {pid} was simulated with another "
                             f"participant model (bullet_therapy {version}); use --redo or another --out")
    for pid, rec in manifest.get("patients", {}).items():
        if pid in patients and rec.get("patient") != patients[pid]:
            raise UsageError(f"bullet-therapy study: {out}: --patients: patient {pid} was drawn otherwise "
                             f"(another --tasks, or bullet_therapy {version}); use the same --tasks to resume "
                             "it, --redo, or another --out")


def _new_plan(manifest, args, options, hashes, cohort, plan, models, patients, seed):
    """``study.json``'s content for this run (the old one's participants and patients kept)."""
    seeds = ("trial seed = bullet_therapy.study.run.trial_seed(seed, participant, task label, "
             "repetition); participant model = bullet_therapy.participant.Cohort(seed).model(participant)")
    new = {"schema": MANIFEST_SCHEMA, "created_at": (manifest or {}).get("created_at") or _now(),
           "version": __version__, "command": _command_line(args), "options": options,
           "task_sha256": {**(manifest or {}).get("task_sha256", {}), **hashes},
           "population": cohort.population.to_dict(), "seeds": seeds,
           "participants": dict((manifest or {}).get("participants", {}))}
    if patients:
        new["seeds"] += ("; patients = bullet_therapy.study.run.study_patients(n, seed, tasks); a patient's trial "
                         "seed = bullet_therapy.study.run.patient_trial_seed(seed, patient, task label, repetition), "
                         f"its calibrated twin (run {CALIBRATED_RUN_OFFSET} + repetition) the same seed")
        new["patient_cohort"] = COHORT.to_dict()
    if patients or (manifest or {}).get("patients"):
        new["patients"] = dict((manifest or {}).get("patients", {}))
    for spec in plan:
        if spec.patient is None and spec.participant not in new["participants"]:
            new["participants"][spec.participant] = {
                "index": spec.index, "seed": participant_seed(seed, spec.index), "model": models[spec.participant]}
    for index, (pid, patient) in enumerate(patients.items(), start=1):
        new["patients"].setdefault(pid, {"index": index, "file": f"{PATIENTS_DIR}/{pid}.json", "patient": patient})
    return new


def _write_patients(out, patients):
    for pid, patient in patients.items():
        # the file the trials read: (re)written when missing or not the patient drawn
        pfile = out / PATIENTS_DIR / f"{pid}.json"
        text = json.dumps(patient, indent=1) + "\n"
        try:
            same = pfile.read_text(encoding="utf-8") == text
        except OSError:
            same = False
        if not same:
            pfile.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(pfile, text)


def _triage(out, plan, patients, models, calibrate, redo, log, trials, err):
    """Which planned trials run: each file kept, set aside (and run) or left as it is.
    Returns ``(pending, kept, occupied)``."""
    from ..trials.journal import journal_in_use
    from .workers import trial_entry

    pending, kept, occupied = [], 0, 0
    for spec in plan:
        path = out / spec.rel_path
        journal = path.with_suffix(".journal")
        if journal.exists():
            if journal_in_use(journal):
                raise UsageError(f"bullet-therapy study: {journal}: a live process writes it (outside the "
                                 "study folder's lock); let it end first")
            moved = set_aside(journal, "broken")
            print(f"study: {journal}: left by a run that did not finish; moved to {moved.name}, "
                  "running the trial again", file=err)
        if redo and path.exists():
            moved = set_aside(path, "redo")
            print(f"study: --redo: {path} set aside as {moved.name}", file=err)
        action, reason, s = check_existing(out, spec, patients.get(spec.participant) if spec.patient else None,
                                           calibrate, models.get(spec.participant))
        if action == "keep":
            kept += 1
            entry = trials.get(spec.rel_path)
            if entry is None or entry.get("status") != "done":    # a file the log missed (a kill)
                entry = trial_entry(spec, path, s.arrays, s.metadata)
                log.append(entry)
                trials[spec.rel_path] = entry
            continue
        if action == "foreign":
            occupied += 1
            print(f"study: {path}: a valid trial that is {reason}: kept as it is; the planned trial is not "
                  "run (move the file away to run it)", file=err)
            continue
        if action in ("broken", "rerun"):
            moved = set_aside(path, "broken" if action == "broken" else "interrupted")
            print(f"study: {path}: {reason}; moved to {moved.name}, running it again", file=err)
        pending.append(spec)
    return pending, kept, occupied


def run_study(args, stream=None):
    """``bullet-therapy study``: run (or resume) a simulated study; returns the exit status.

    ``args``: a `StudySpec`.
    Bad usage raises `cli.UsageError` / `errors.BadInput` (the CLI turns them into one line
    and exit 2), among them a folder another live process writes (`study_lock.LockHeld`).
    Prints one summary line on stdout; progress and notes go to ``stream`` (stderr).
    """
    from ..storage.study_lock import acquire

    err = stream or sys.stderr
    n, n_patients, k, side, audio = _check_usage(args)
    tasks = _load_tasks(args.tasks)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"bullet-therapy study: --out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    lock = acquire(out, "study", stream=err)
    try:
        return _run_locked(args, out, n, n_patients, k, side, audio, tasks, lock, err)
    finally:
        lock.release()


def _run_locked(args, out, n, n_patients, k, side, audio, tasks, lock, err):
    from .workers import StopFlag, run_in_process, run_pool, shared_stop
    from . import workers as study_workers
    from ..trials.trial import interrupts_end

    seed = int(getattr(args, "seed", 0) or 0)
    jobs = max(1, int(getattr(args, "jobs", 1) or 1))
    calibrate = bool(getattr(args, "calibrate_shoulder", False))
    redo = bool(getattr(args, "redo", False))
    cohort = Cohort(seed)
    manifest = read_manifest(out)
    width = _id_width(n, None if redo else manifest)
    plan = plan_study(n, k, tasks, seed, width)
    drawn = study_patients(n_patients, seed, tasks)
    patients = {p.name: p.to_dict() for p in drawn}
    plan += plan_patients(drawn, k, tasks, seed)
    models = {}
    for spec in plan:
        if spec.patient is None and spec.participant not in models:
            models[spec.participant] = cohort.model(spec.index).to_dict()
    options = {"participants": n, "repetitions": k, "tasks": [name for name, _ in tasks],
               "seed": seed, "audio": audio, "side": side}
    if calibrate:
        options["calibrate_shoulder"] = True
    if n_patients:
        options["patients"] = n_patients
    hashes = {spec.label: spec.task_sha256 for spec in plan}
    if manifest is not None and not redo:
        _refuse_changes(out, manifest, options, hashes, models, patients)

    # Nothing has moved so far; from here on the folder is changed (under the lock).
    if manifest is not None and redo:
        for name in (MANIFEST_NAME, LOG_NAME):
            if (out / name).exists():
                moved = set_aside(out / name, "redo")
                print(f"study: --redo: {out / name} set aside as {moved.name}", file=err)
        manifest = None
    log = StudyLog(out)
    try:
        if manifest is not None and manifest.get("schema") == OLD_SCHEMA:
            kept_as = convert_old(out, read_plan(out), log)
            print(f"study: {out / MANIFEST_NAME}: made by an earlier version; its trials are now lines of "
                  f"{LOG_NAME}, the old file is kept as {kept_as.name}", file=err)
        new = _new_plan(manifest, args, options, hashes, cohort, plan, models, patients, seed)
        old = read_plan(out)
        if old is None or {k_: v for k_, v in old.items() if k_ != "command"} != \
                {k_: v for k_, v in new.items() if k_ != "command"}:
            write_plan(out, new)
        log.invocation(_command_line(args), __version__)
        _write_patients(out, patients)
        trials = dict((manifest or {}).get("trials", {}))
        pending, kept, occupied = _triage(out, plan, patients, models, calibrate, redo, log, trials, err)

        job = {"out": str(out), "side": side, "audio": audio, "seed": seed, "models": models,
               "calibrate_shoulder": calibrate, "twin_offset": CALIBRATED_RUN_OFFSET, "lock": lock.info}
        bar = ProgressBar("study", len(plan), " trials", stream=err, each_item=True)
        done = kept + occupied
        bar.update(done)
        wall0 = time.perf_counter()
        failures = {"bad_input": [], "error": []}
        ran, interrupted = [], []

        def handle(kind, payload):
            nonlocal done
            if kind == "done":
                log.append(payload)
                trials[payload["file"]] = payload
                ran.append(payload["file"])
                if payload.get("status") == "interrupted":
                    interrupted.append(payload["file"])
                done += 1
                bar.update(done)
            elif kind in failures:
                log.append({"file": payload["file"], "status": "failed", "finished_at": _now()})
                failures[kind].append(payload)

        pool = jobs > 1 and len(pending) > 1
        stop = shared_stop() if pool else StopFlag()

        def on_signal(name):
            if not stop.value:
                stop.value = int(signal.Signals[name])

        with interrupts_end(on_signal):
            if pool:
                run_pool([[spec] for spec in pending], job, jobs, handle, failures, stop,
                         lambda: bar.update(done))
            elif pending:
                study_workers._STOP, study_workers._TICK = stop, lambda: bar.update(done)
                try:
                    run_in_process(pending, job, handle)
                finally:
                    study_workers._STOP = study_workers._TICK = None
        bar.close()
    finally:
        log.close()
    wall = time.perf_counter() - wall0

    if failures["bad_input"]:
        first = failures["bad_input"][0]
        raise BadInput(f"study: {first['file']}: {first['message']}")
    if failures["error"]:
        for f in failures["error"]:
            print(f"study: {f['file']}: internal error:\n{f['traceback']}", file=err, end="")
        print("bullet-therapy: internal error (a bug: please report it with the lines above)", file=err)
        return EXIT_INTERNAL
    who = f"{n} participant(s)" + (f" and {n_patients} patient(s)" if n_patients else "")
    failed = sum(trials.get(f, {}).get("status") == "calibration_failed" for f in ran)
    note = f", {failed} calibrated twin(s) whose calibration was refused" if failed else ""
    note += f", {occupied} planned name(s) held by another trial" if occupied else ""
    print(f"{out}: {len(plan)} trials of {who} ({len(ran)} run, {kept} kept{note}) in {wall:.1f} s; "
          f"manifest {out / MANIFEST_NAME}")
    if stop.value:
        name = signal.Signals(stop.value).name
        left = len(pending) - len(ran)
        cut = f" ({', '.join(str(out / f) for f in interrupted)}: run again on resume)" if interrupted else ""
        print(f"study: {name}: stopped handing out trials; {len(ran)} saved this run, {len(interrupted)} of them "
              f"cut short{cut}, {left} not run; the same command resumes", file=err)
        return EXIT_SIGINT if name == "SIGINT" else EXIT_SIGTERM
    return EXIT_OK
