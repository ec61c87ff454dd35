"""The study protocol of one real participant (paper Sec. III-D), one step at a time.

Familiarisation first, then every task K times in the order given (the paper: A, B, C, five
times each, easiest first), with breaks between the trials as the participant needs them.
The steps and the file names are those of the headless study (`bullet_therapy.study`)::

    <out>/sub-<id>/sub-<id>_task-fam_run-1.npz        familiarisation: once, run 1
    <out>/sub-<id>/sub-<id>_task-A_run-1.npz ... sub-<id>_task-C_run-<K>.npz

so that ``bullet-therapy analyze <out>`` reads a study made in the GUI like a simulated one.

A step is *done* when its file exists and reads back (`session_file.read_session`); the next
step is always the first one not done, so re-opening the protocol for a participant resumes
where they stopped and never overwrites a file. A file at a step's name that does not read
back, and a journal left there by a trial cut short, are renamed aside (``<name>.broken``,
``.broken-2``, ...) before the step runs again: nothing is deleted.

Plain Python, no Tk: the operator window (`gui.operator_window.OperatorApp`) shows the steps
and runs each one as an ordinary trial.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from pathlib import Path

from bullet_therapy.errors import BadInput
from bullet_therapy.journal import SUFFIX as JOURNAL_SUFFIX
from bullet_therapy.session_file import SessionFileError, read_session, sanitize_label, session_path
from bullet_therapy.study import FAMILIARISATION, trial_seed

__all__ = ["DEFAULT_TASKS", "DEFAULT_REPETITIONS", "Step", "Protocol", "set_aside"]

DEFAULT_TASKS = (FAMILIARISATION, "A", "B", "C")
DEFAULT_REPETITIONS = 5


@dataclass(frozen=True)
class Step:
    """One trial of the protocol."""

    index: int              # 1-based position in the protocol
    task: str               # what the trial's --task is (a built-in name or a task file)
    label: str              # the task's label in file names
    run: int                # the repetition, 1-based; also the file's run number
    repetitions: int        # how many times this task runs (1 for a familiarisation)
    familiarisation: bool
    path: Path              # where its session file goes
    seed: int               # the trial's seed (it only drives the simulated participant)

    def describe(self):
        """``"familiarisation (task fam)"`` or ``"task B, repetition 2 of 5"``."""
        if self.familiarisation:
            return f"familiarisation (task {self.label})"
        return f"task {self.label}, repetition {self.run} of {self.repetitions}"


def set_aside(path, suffix="broken"):
    """Rename ``path`` to ``<name>.<suffix>`` (or ``.<suffix>-2``, ...), never over another
    file; returns the new path."""
    path = Path(path)
    for k in range(1, 10000):
        target = path.with_name(f"{path.name}.{suffix}" + ("" if k == 1 else f"-{k}"))
        if not target.exists() and not target.is_symlink():
            os.rename(path, target)
            return target
    raise OSError(f"{path}: no free name to set it aside")


def _participant_number(pid):
    """The participant number of the trial seeds: the id itself when it is a number (as in
    the headless study), else a checksum of it."""
    return int(pid) if pid.isdigit() else zlib.crc32(pid.encode("utf-8"))


class Protocol:
    """The protocol of one participant: its steps, which are done, which comes next.

    ``tasks``: task names or task-file paths, in order; a familiarisation task (one with a
    ``familiarisation`` key, like ``fam``) runs once, every other task ``repetitions`` times.
    ``out_dir``: the study folder; the files go to ``out_dir/sub-<id>/``.
    Raises `BadInput` (a task that cannot be loaded names its file and field; a bad id, a bad
    number of repetitions, two tasks sharing a file label).
    """

    def __init__(self, participant, out_dir, tasks=DEFAULT_TASKS, repetitions=DEFAULT_REPETITIONS,
                 seed=0):
        from bullet_therapy.tasks import load_task

        try:
            self.participant = sanitize_label(str(participant).strip(), "participant id")
        except ValueError as e:
            raise BadInput(str(e)) from None
        if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
            try:
                repetitions = int(str(repetitions).strip())
                if repetitions < 1:
                    raise ValueError
            except ValueError:
                raise BadInput(f"repetitions: expected a whole number >= 1, got {repetitions!r}") from None
        self.repetitions = repetitions
        tasks = [str(t) for t in tasks]
        if not tasks:
            raise BadInput("protocol: no tasks")
        self.tasks = tuple(tasks)
        self.out_dir = Path(out_dir)
        self.sub_dir = self.out_dir / f"sub-{self.participant}"
        self.seed = int(seed)
        number = _participant_number(self.participant)
        steps, labels = [], {}
        for name in tasks:
            task = load_task(name)          # TaskError (BadInput) names the file and the field
            label = task.label
            if label.lower() in labels:
                raise BadInput(f"protocol: {name} and {labels[label.lower()]} both name their files "
                               f"task-{label}")
            labels[label.lower()] = name
            fam = task.familiarisation is not None
            k_max = 1 if fam else repetitions
            for run in range(1, k_max + 1):
                steps.append(Step(len(steps) + 1, name, label, run, k_max, fam,
                                  session_path(self.sub_dir, self.participant, label, run),
                                  trial_seed(self.seed, number, label, run)))
        self.steps = tuple(steps)
        self._valid = {}              # path -> (mtime_ns, size) of a file that read back

    def __len__(self):
        return len(self.steps)

    # -- what is done ---------------------------------------------------------------------
    def is_done(self, step):
        """Its file exists and reads back (checked once per version of the file)."""
        path = step.path
        try:
            st = path.stat()
        except OSError:
            return False
        key = (st.st_mtime_ns, st.st_size)
        if self._valid.get(path) == key:
            return True
        try:
            read_session(path)
        except SessionFileError:
            return False
        self._valid[path] = key
        return True

    def done(self):
        """The steps done, in protocol order."""
        return [s for s in self.steps if self.is_done(s)]

    def next_step(self):
        """The first step not done, or None when the protocol is complete."""
        return next((s for s in self.steps if not self.is_done(s)), None)

    def progress(self):
        """``(steps done, steps in all)``."""
        return len(self.done()), len(self.steps)

    # -- before a step runs ---------------------------------------------------------------
    def prepare(self, step):
        """Make the step's file name free: a file there that does not read back and a journal
        left by a trial cut short are renamed aside. Returns one note per file moved."""
        notes = []
        if step.path.exists() and not self.is_done(step):
            moved = set_aside(step.path)
            notes.append(f"{step.path.name} did not read back: kept as {moved.name}")
        journal = step.path.with_suffix(JOURNAL_SUFFIX)
        if journal.exists():
            moved = set_aside(journal)
            notes.append(f"{journal.name} (a trial cut short, not assembled) kept as {moved.name}")
        return notes

    def metadata(self, step):
        """What a step's session file records about the protocol (``metadata["protocol"]``)."""
        return {"step": step.index, "steps": len(self.steps), "task": step.task,
                "repetition": step.run, "repetitions": step.repetitions,
                "tasks": list(self.tasks), "study_repetitions": self.repetitions}
