"""A whole simulated human-factors study (paper Sec. III-D): ``bullet-therapy study``.

For each simulated participant: a familiarisation trial (task ``fam``), then every task K
times, in the order given (the paper: A, B, C, 5 times each, easiest first). One session
file per trial, under ``DIR/sub-<id>/`` with BIDS-like names::

    DIR/study.json                         the manifest (what ran, with which seeds/parameters)
    DIR/sub-01/sub-01_task-fam_run-1.npz   familiarisation (gain and delay in its metadata)
    DIR/sub-01/sub-01_task-A_run-1.npz ... sub-01_task-C_run-5.npz

Participants are drawn from the calibrated population (`participant.Cohort`), each trial's
seed is derived from ``(--seed, participant, task, repetition)`` (`trial_seed`), so a study
is reproducible trial by trial, whatever ``--jobs`` and whatever was resumed.

Resuming: running the same command again keeps every trial whose file reads back
(`session_file.read_session`) and that the manifest records as this very trial (same seed,
same task file, same file content); a missing trial is run, a broken or foreign file is
renamed aside (``<name>.broken``, ``.broken-2``, ...) and the trial redone. A study folder
made with another ``--seed``, ``--side`` or participant model is refused (exit 2).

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

import concurrent.futures as cf
import hashlib
import json
import math
import multiprocessing as mp
import os
import queue as queue_mod
import sys
import time
import traceback
import zlib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__
from .errors import EXIT_INTERNAL, EXIT_OK, BadInput, UsageError
from .atomic import write_atomic
from .participant import Cohort, ParticipantModel, participant_seed, trial_seed
from .patient import COHORT
from .progress import ProgressBar
from .session_file import SessionFileError, read_session, session_path

__all__ = ["MANIFEST_NAME", "MANIFEST_SCHEMA", "StudySpec", "TrialSpec", "trial_seed", "plan_study",
           "plan_patients", "patient_trial_seed", "study_patients", "run_study", "read_manifest",
           "CALIBRATED_RUN_OFFSET"]

MANIFEST_NAME = "study.json"
MANIFEST_SCHEMA = "bullet_therapy.study/1"
FAMILIARISATION = "fam"
#: A patient's calibrated twin of raw run k is run this + k (see the module docstring).
CALIBRATED_RUN_OFFSET = 100
PATIENTS_DIR = "patients"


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
    from .tasks import load_task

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
    from .tasks import load_task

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
    from .tasks import load_task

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


# --------------------------------------------------------------------------- the manifest

def _now():
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _finite_or_none(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _write_json_atomic(path, data):
    """Write JSON so that the file is either the old one or the complete new one."""
    write_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def read_manifest(out_dir):
    """The study manifest of ``out_dir`` as a dict, or None if there is none.

    Raises SessionFileError (bad input) if it exists but is not a study manifest.
    """
    path = Path(out_dir) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SessionFileError(path, None, f"unreadable study manifest ({e}); move it away to start afresh") from None
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA:
        raise SessionFileError(path, "schema", f"not a {MANIFEST_SCHEMA} manifest")
    return data


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _aside(path):
    """Rename a broken or foreign file out of the way (never overwritten); returns the new path."""
    path = Path(path)
    for k in range(1, 10000):
        target = path.with_name(path.name + (".broken" if k == 1 else f".broken-{k}"))
        if not target.exists() and not target.is_symlink():
            os.rename(path, target)
            return target
    raise OSError(f"{path}: no free name to move it aside")


def _check_existing(out_dir, spec, manifest_trials, patient=None, calibrate=False):
    """``None`` if the trial's file is complete and valid and the manifest says it is this
    trial (of the simulated ``patient``, a patient dict, for a patient's trial); otherwise the
    reason it must be (re)done, or "missing"."""
    path = Path(out_dir) / spec.rel_path
    if not path.exists():
        return "missing"
    entry = manifest_trials.get(spec.rel_path)
    try:
        s = read_session(path)
    except SessionFileError as e:
        return f"unreadable ({e.reason})"
    if entry is None or entry.get("status") != "done":
        return "not recorded as done in the study manifest"
    want = spec.to_dict()
    for key in ("participant", "label", "run", "seed", "task_sha256"):
        if entry.get(key) != want[key]:
            return f"the manifest records another trial ({key} {entry.get(key)!r}, expected {want[key]!r})"
    meta = s.metadata
    if (str(meta.get("participant")) != spec.participant or meta.get("task") != spec.label
            or meta.get("run") != spec.repetition or meta.get("seed") != spec.seed):
        return "the file's metadata is of another trial"
    if spec.patient is None and bool(meta.get("gh_calibration")) != bool(calibrate):
        return "the file's trial was calibrated otherwise (--calibrate-shoulder)"
    if spec.patient is not None and (meta.get("patient") != patient
                                     or bool((meta.get("study") or {}).get("calibrated_twin")) != spec.calibrate):
        return "the file's metadata is of another patient or calibration"
    if entry.get("sha256") and entry["sha256"] != _sha256(path):
        return "its content differs from what the manifest recorded"
    return None


# --------------------------------------------------------------------------- running trials



def _run_one(spec, job):
    """Run one trial in this process and write its file; returns the manifest entry."""
    from .inputs import SimInput
    from .metrics import response_delay
    from .trial import Trial, TrialSpec

    out_dir = Path(job["out"])
    sub_dir = out_dir / f"sub-{spec.participant}"
    path = out_dir / spec.rel_path
    # A journal left by a run that was killed would make this trial take the next run
    # number: it is moved aside with the broken files (the trial is run again).
    stale = path.with_suffix(".journal")
    if stale.exists():
        moved = _aside(stale)
        print(f"study: {stale}: left by a run that did not finish; moved to {moved.name}, "
              "running the trial again", file=sys.stderr)
    if spec.patient is None:
        model = ParticipantModel.from_dict(job["models"][spec.participant])
        extra = {"study": {"seed": job["seed"], "participant_index": spec.index,
                           "participant_seed": participant_seed(job["seed"], spec.index),
                           "repetition": spec.repetition, "trial_seed": spec.seed,
                           "task_sha256": spec.task_sha256},
                 "participant_model": model.to_dict()}
        trial_spec = TrialSpec(task=spec.task, participant=spec.participant, run=spec.repetition,
                               seed=spec.seed, side=job["side"], audio=job["audio"], input="sim",
                               out=str(sub_dir), extra=extra,
                               calibrate_shoulder=bool(job.get("calibrate_shoulder")),
                               notes=f"simulated study, participant {spec.index}, repetition {spec.repetition}")
        source = SimInput(model, seed=spec.seed)
    else:
        # The patient presses through `inputs.PatientInput`, which Trial.open builds from the
        # patient file (with the trial's seed); their true GH offset comes from the file too.
        repetition = spec.repetition - (CALIBRATED_RUN_OFFSET if spec.calibrate else 0)
        extra = {"study": {"seed": job["seed"], "patient_index": spec.index, "patient_file": spec.patient,
                           "repetition": repetition, "trial_seed": spec.seed,
                           "task_sha256": spec.task_sha256, "calibrated_twin": spec.calibrate,
                           "twin_of": spec.twin_of}}
        what = f"calibrated twin of {spec.twin_of}" if spec.calibrate else f"repetition {repetition}"
        trial_spec = TrialSpec(task=spec.task, participant=spec.participant, run=spec.repetition,
                               seed=spec.seed, side=job["side"], audio=job["audio"], input="sim",
                               out=str(sub_dir), extra=extra, patient=str(out_dir / spec.patient),
                               calibrate_shoulder=spec.calibrate,
                               notes=f"simulated study, patient {spec.participant}, {what}")
        source = None
    wall0 = time.perf_counter()
    trial = Trial.open(trial_spec, source=source, accelerated_audio_note=False)
    try:
        trial.begin()
        trial.run()
        saved = trial.save()       # NotSaved (exit 4) names what failed and where the data is
    finally:
        trial.close()
    written, arrays, metadata = saved.path, saved.arrays, saved.metadata
    if Path(written).resolve() != path.resolve():
        raise RuntimeError(f"{spec.rel_path}: the trial was saved as {written}")
    has_ref = bool(np.any(np.isfinite(arrays["reference_intensity"])))
    # A patient answers what they feel, not the task's reference: their delay is against that.
    ref_i = arrays["felt_intensity"] if spec.patient is not None else arrays["reference_intensity"]
    if spec.patient is not None:
        has_ref = bool(np.any(np.isfinite(ref_i))) and "familiarisation" not in metadata
    entry = {**spec.to_dict(), "file": spec.rel_path, "status": "done", "finished_at": _now(),
             "wall_s": round(time.perf_counter() - wall0, 3), "sha256": _sha256(path),
             "n_samples": int(len(arrays["t"])),
             "intensity_score": _finite_or_none(arrays["intensity_score"]),
             "map_score": _finite_or_none(arrays["map_score"]),
             "map_score_layer": _finite_or_none(arrays["map_score_layer"]),
             "delay_s": _finite_or_none(response_delay(arrays["t"], ref_i, arrays["intensity"]))
             if has_ref else None}
    if "recovery" in metadata:
        entry["recovery"] = metadata["recovery"]
    if spec.calibrate:
        entry["gh_calibration"] = metadata.get("gh_calibration")
    if "familiarisation" in metadata:
        fam = metadata["familiarisation"]
        entry["familiarisation"] = {"gain": _finite_or_none(fam.get("gain")),
                                    "delay_s": _finite_or_none(fam.get("delay_s"))}
    return entry


def _run_participant(specs, job, report):
    """Run one participant's pending trials in order; ``report(kind, payload)`` after each.

    Stops at the first failure (``"bad_input"`` or ``"error"``). Returns the reports.
    """
    reports = []

    def say(kind, payload):
        reports.append((kind, payload))
        report(kind, payload)

    from .gh_calibration import CalibrationError

    for spec in specs:
        try:
            entry = _run_one(spec, job)
        except CalibrationError as e:
            if not spec.calibrate:
                say("bad_input", {"file": spec.rel_path, "message": str(e)})
                break
            # a twin whose calibration is refused is a result (that patient's shoulder could
            # not be fitted), not a broken study: recorded, and tried again on resume
            say("done", {**spec.to_dict(), "file": spec.rel_path, "status": "calibration_failed",
                         "finished_at": _now(), "message": str(e)})
            continue
        except BadInput as e:
            say("bad_input", {"file": spec.rel_path, "message": str(e)})
            break
        except Exception:  # noqa: BLE001 - reported to the parent, which decides
            say("error", {"file": spec.rel_path, "traceback": traceback.format_exc()})
            break
        say("done", entry)
    return reports


_WORKER_QUEUE = None


def _worker_init(q):
    global _WORKER_QUEUE
    _WORKER_QUEUE = q


def _worker_trials(specs, job):
    """Process-pool entry point: trials (one, as `_run_pool` hands them out). Each report goes
    through the shared queue as it happens (progress, manifest) and all of them come back as
    the result too."""
    def report(kind, payload):
        try:
            _WORKER_QUEUE.put((kind, payload))
        except Exception:  # noqa: BLE001 - progress only; the result carries the reports
            pass
    return _run_participant(specs, job, report)


def _run_pool(by_participant, job, jobs, handle, failures):
    """Trials in ``jobs`` spawned processes, one trial a unit of work, in the plan's order;
    ``handle`` sees every report once. (Trials are independent: each has its own seed and
    file. Handing out whole participants left a worker idle for up to a participant's trials:
    3 participants on 2 processes scaled 1.5x at best.)"""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    seen = set()

    def once(kind, payload):
        key = (kind, payload.get("file"))
        if key not in seen:
            seen.add(key)
            handle(kind, payload)

    def drain():
        while True:
            try:
                kind, payload = q.get_nowait()
            except queue_mod.Empty:
                return
            once(kind, payload)

    units = [[spec] for specs in by_participant.values() for spec in specs]
    ex = cf.ProcessPoolExecutor(max_workers=min(jobs, len(units)), mp_context=ctx,
                                initializer=_worker_init, initargs=(q,))
    try:
        remaining = {ex.submit(_worker_trials, unit, job) for unit in units}
        while remaining:
            finished, remaining = cf.wait(remaining, timeout=0.25)
            drain()
            for f in finished:
                if f.cancelled():
                    continue
                exc = f.exception()
                if exc is not None:   # the worker process itself died
                    failures["error"].append({"file": "(worker process)", "traceback": "".join(
                        traceback.format_exception(type(exc), exc, exc.__traceback__))})
                    continue
                for kind, payload in f.result():
                    once(kind, payload)
            if failures["bad_input"] or failures["error"]:
                for f in remaining:
                    f.cancel()
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
    drain()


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


def _command_line(args):
    parts = ["bullet-therapy", "study", "--participants", str(args.participants), "--repetitions",
             str(args.repetitions), "--tasks", str(args.tasks), "--out", str(args.out), "--seed",
             str(args.seed), "--audio", str(args.audio), "--side", str(args.side), "--jobs", str(args.jobs)]
    if int(getattr(args, "patients", 0) or 0):
        parts[4:4] = ["--patients", str(args.patients)]
    if getattr(args, "calibrate_shoulder", False):
        parts.append("--calibrate-shoulder")
    return " ".join(parts)


def run_study(args, stream=None):
    """``bullet-therapy study``: run (or resume) a simulated study; returns the exit status.

    ``args``: a `StudySpec`.
    Bad usage raises `cli.UsageError` / `errors.BadInput` (the CLI turns them into one line
    and exit 2). Prints one summary line on stdout; progress and notes go to ``stream``
    (stderr).
    """
    err = stream or sys.stderr
    n = int(args.participants or 0)
    n_patients = int(getattr(args, "patients", 0) or 0)
    k = int(args.repetitions)
    seed = int(getattr(args, "seed", 0) or 0)
    side = getattr(args, "side", "left") or "left"
    jobs = max(1, int(getattr(args, "jobs", 1) or 1))
    calibrate = bool(getattr(args, "calibrate_shoulder", False))
    audio = _resolve_study_audio(getattr(args, "audio", "none") or "none")
    if n < 0 or n_patients < 0 or (n < 1 and n_patients < 1):
        raise UsageError("bullet-therapy study: --participants / --patients: give at least one participant "
                         "or patient (each a whole number >= 0)")
    if k < 1:
        raise UsageError("bullet-therapy study: --repetitions must be >= 1")
    if n_patients and k >= CALIBRATED_RUN_OFFSET:
        raise UsageError(f"bullet-therapy study: --repetitions: at most {CALIBRATED_RUN_OFFSET - 1} with "
                         f"--patients (calibrated twins are runs {CALIBRATED_RUN_OFFSET + 1} and up)")
    if side not in ("left", "right"):
        raise UsageError(f"bullet-therapy study: --side: expected left or right, got {side!r}")
    tasks = _load_tasks(args.tasks)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"bullet-therapy study: --out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)

    cohort = Cohort(seed)
    manifest = read_manifest(out)
    width = _id_width(n, manifest)
    plan = plan_study(n, k, tasks, seed, width)
    drawn = study_patients(n_patients, seed, tasks)
    patients = {p.name: p.to_dict() for p in drawn}
    plan += plan_patients(drawn, k, tasks, seed)
    models = {}
    for spec in plan:
        if spec.patient is None and spec.participant not in models:
            models[spec.participant] = cohort.model(spec.index).to_dict()

    if manifest is not None:
        old = manifest.get("options", {})
        for key, value in (("seed", seed), ("side", side)):
            if key in old and old[key] != value:
                raise UsageError(f"bullet-therapy study: {out} holds a study run with --{key} {old[key]}; "
                                 f"use the same --{key} to resume it, or another --out")
        for pid, rec in manifest.get("participants", {}).items():
            if pid in models and rec.get("model") != models[pid]:
                raise UsageError(f"bullet-therapy study: {out}: participant {pid} was simulated with another "
                                 f"participant model (bullet_therapy {manifest.get('version', '?')}); "
                                 "use another --out")
        for pid, rec in manifest.get("patients", {}).items():
            if pid in patients and rec.get("patient") != patients[pid]:
                raise UsageError(f"bullet-therapy study: {out}: patient {pid} was drawn otherwise (another "
                                 f"--tasks, or bullet_therapy {manifest.get('version', '?')}); use the same "
                                 "--tasks to resume it, or another --out")
    else:
        manifest = {"schema": MANIFEST_SCHEMA, "created_at": _now(), "participants": {}, "trials": {},
                    "invocations": []}
    options = {"participants": n, "repetitions": k, "tasks": [name for name, _ in tasks],
               "seed": seed, "audio": audio, "side": side, "jobs": jobs}
    if calibrate:
        options["calibrate_shoulder"] = True
    seeds = ("trial seed = bullet_therapy.study.trial_seed(seed, participant, task label, "
             "repetition); participant model = bullet_therapy.participant.Cohort(seed).model(participant)")
    if n_patients:
        options["patients"] = n_patients
        seeds += ("; patients = bullet_therapy.study.study_patients(n, seed, tasks); a patient's trial seed = "
                  "bullet_therapy.study.patient_trial_seed(seed, patient, task label, repetition), its "
                  f"calibrated twin (run {CALIBRATED_RUN_OFFSET} + repetition) the same seed")
        manifest["patient_cohort"] = COHORT.to_dict()
    manifest.update({
        "version": __version__, "updated_at": _now(), "command": _command_line(args),
        "options": options, "population": cohort.population.to_dict(), "seeds": seeds,
    })
    manifest.setdefault("invocations", []).append({"at": _now(), "command": _command_line(args)})
    for spec in plan:
        if spec.patient is None and spec.participant not in manifest["participants"]:
            manifest["participants"][spec.participant] = {
                "index": spec.index, "seed": participant_seed(seed, spec.index),
                "model": models[spec.participant]}
    for index, (pid, patient) in enumerate(patients.items(), start=1):
        manifest.setdefault("patients", {}).setdefault(pid, {
            "index": index, "file": f"{PATIENTS_DIR}/{pid}.json", "patient": patient})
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
    trials = manifest["trials"]

    # What is already done, what must be (re)done.
    pending, kept = [], 0
    for spec in plan:
        reason = _check_existing(out, spec, trials, patients.get(spec.participant) if spec.patient else None,
                                 calibrate)
        if reason is None:
            kept += 1
            continue
        path = out / spec.rel_path
        if reason != "missing":
            moved = _aside(path)
            print(f"study: {path}: {reason}; moved to {moved.name}, running it again", file=err)
        trials[spec.rel_path] = {**spec.to_dict(), "file": spec.rel_path, "status": "pending"}
        pending.append(spec)
    _write_json_atomic(out / MANIFEST_NAME, manifest)

    by_participant = {}
    for spec in pending:
        by_participant.setdefault(spec.participant, []).append(spec)
    job = {"out": str(out), "side": side, "audio": audio, "seed": seed, "models": models,
           "calibrate_shoulder": calibrate}

    bar = ProgressBar("study", len(plan), " trials", stream=err)
    done = kept
    bar.update(done)
    wall0 = time.perf_counter()
    failures = {"bad_input": [], "error": []}

    def handle(kind, payload):
        nonlocal done
        if kind == "done":
            trials[payload["file"]] = payload
            done += 1
            manifest["updated_at"] = _now()
            _write_json_atomic(out / MANIFEST_NAME, manifest)
            bar.update(done)
        else:
            if payload["file"] in trials:
                trials[payload["file"]]["status"] = "failed"
            failures[kind].append(payload)
            _write_json_atomic(out / MANIFEST_NAME, manifest)

    if by_participant:
        if jobs == 1 or len(pending) == 1:
            for specs in by_participant.values():
                _run_participant(specs, job, handle)
                if failures["bad_input"] or failures["error"]:
                    break
        else:
            _run_pool(by_participant, job, jobs, handle, failures)
    bar.close()
    wall = time.perf_counter() - wall0

    if failures["bad_input"]:
        first = failures["bad_input"][0]
        raise BadInput(f"study: {first['file']}: {first['message']}")
    if failures["error"]:
        for f in failures["error"]:
            print(f"study: {f['file']}: internal error:\n{f['traceback']}", file=err, end="")
        print("bullet-therapy: internal error (a bug: please report it with the lines above)", file=err)
        return EXIT_INTERNAL
    ran = len(pending)
    who = f"{n} participant(s)" + (f" and {n_patients} patient(s)" if n_patients else "")
    failed = sum(trials[s.rel_path].get("status") == "calibration_failed" for s in pending)
    note = f", {failed} calibrated twin(s) whose calibration was refused" if failed else ""
    print(f"{out}: {len(plan)} trials of {who} ({ran} run, {kept} kept{note}) in {wall:.1f} s; "
          f"manifest {out / MANIFEST_NAME}")
    return EXIT_OK
