"""The study protocol of one real participant (paper Sec. III-D), one step at a time.

Familiarisation first, then every task K times in the order given (the paper: A, B, C, five
times each, easiest first), with breaks between the trials as the participant needs them.
A step is a `bullet_therapy.study.spec.PlannedTrial`, planned as the headless study plans a
participant (`bullet_therapy.study.plan.plan_participant`): the same file names and seeds::

    <out>/sub-<id>/sub-<id>_task-fam_run-1.npz        familiarisation: once, run 1
    <out>/sub-<id>/sub-<id>_task-A_run-1.npz ... sub-<id>_task-C_run-<K>.npz

so that ``bullet-therapy analyze <out>`` reads a study made in the GUI like a simulated one.

A step is *done* when its file exists, reads back (`session_file.read_session`) and did not
end by a signal or a crash (`trial_end.needs_rerun`: a trial ended by a protective stop, a
hold limit or a held region is done, though incomplete; the operator window's stop dialog
still offers to repeat it). The next step is always the first one not done, so re-opening the
protocol for a participant resumes where they stopped and never overwrites a file. Before a
step runs again, a file at its name that does not read back is renamed ``<name>.broken``
(``.broken-2``, ...), one cut short by a signal or a crash ``<name>.interrupted``, and a
journal left there by a trial cut short ``<name>.journal.broken``: nothing is deleted.

In a study folder (``<out>`` or its parent holds ``study.json``) the protocol is the folder's
one writer: it holds ``<out>/.lock`` (`bullet_therapy.storage.study_lock`) from its creation until
`Protocol.close` (or until it is dropped), and is refused (`BadInput`, one line naming the
holder) while another live process writes there.

Plain Python, no Tk: the operator window (`gui.operator_window.OperatorApp`) shows the steps
and runs each one as an ordinary trial.
"""

from __future__ import annotations

import weakref
import zlib
from pathlib import Path

from ..errors import BadInput
from ..trials.journal import SUFFIX as JOURNAL_SUFFIX
from ..trials.journal import journal_in_use
from ..storage.session_file import SessionFileError, read_session, sanitize_label
from ..study.plan import plan_participant
from ..study.spec import FAMILIARISATION
from ..storage.study_lock import acquire_for
from ..study.manifest import set_aside
from ..trial_end import needs_rerun

__all__ = ["DEFAULT_TASKS", "DEFAULT_REPETITIONS", "Protocol", "set_aside"]   # set_aside: study_manifest's

DEFAULT_TASKS = (FAMILIARISATION, "A", "B", "C")
DEFAULT_REPETITIONS = 5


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
        from ..tasks import load_task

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
        loaded, labels = [], {}
        for name in tasks:
            task = load_task(name)          # TaskError (BadInput) names the file and the field
            label = task.label
            if label.lower() in labels:
                raise BadInput(f"protocol: {name} and {labels[label.lower()]} both name their files "
                               f"task-{label}")
            labels[label.lower()] = name
            loaded.append((name, task))
        #: the steps: `PlannedTrial` s under ``out_dir``, ``index`` their place in the protocol
        self.steps = tuple(plan_participant(self.participant, _participant_number(self.participant), loaded,
                                            repetitions, self.seed, folder=self.out_dir))
        self._valid = {}              # path -> (mtime_ns, size, rerun) of a file that read back
        self._lock = None             # the study folder's lock (`lock`)
        self.lock()                   # refused here, where the window reports a BadInput

    def __len__(self):
        return len(self.steps)

    # -- what is done ---------------------------------------------------------------------
    def is_done(self, step):
        """Its file exists, reads back and was not cut short by a signal or a crash (checked
        once per version of the file)."""
        return self._state(step) == "done"

    def _state(self, step):
        """``missing``, ``broken`` (does not read back), ``rerun`` (a signal or a crash ended
        it) or ``done``."""
        path = step.path
        try:
            st = path.stat()
        except OSError:
            return "missing"
        key = (st.st_mtime_ns, st.st_size)
        known = self._valid.get(path)
        if known is not None and known[:2] == key:
            return known[2]
        try:
            state = "rerun" if needs_rerun(read_session(path).metadata) else "done"
        except SessionFileError:
            return "broken"
        self._valid[path] = (*key, state)
        return state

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
        """Make the step's file name free: a file there that does not read back or that a
        signal or a crash cut short, and a journal left by a trial cut short, are renamed
        aside (in a study folder under its lock, held since the protocol was made). Returns
        one note per file moved."""
        notes = []
        state = self._state(step)
        if state == "broken" and step.path.exists():
            moved = set_aside(step.path)
            notes.append(f"{step.path.name} did not read back: kept as {moved.name}")
        elif state == "rerun":
            moved = set_aside(step.path, "interrupted")
            notes.append(f"{step.path.name} was cut short (a signal or a crash): kept as {moved.name}")
        journal = step.path.with_suffix(JOURNAL_SUFFIX)
        if journal.exists() and journal_in_use(journal):
            # another program's running trial: left alone (the step's trial is then refused
            # its run, one line, until that one ends)
            notes.append(f"{journal.name} is being written by another program: left alone")
        elif journal.exists():
            moved = set_aside(journal)
            notes.append(f"{journal.name} (a trial cut short, not assembled) kept as {moved.name}")
        return notes

    def lock(self):
        """Hold the study folder's lock while the protocol writes there (nothing outside a
        study folder). Raises `BadInput` (one line naming the holder) when another live
        process writes there."""
        if self._lock is None:
            self._lock = acquire_for(self.out_dir, f"GUI protocol sub-{self.participant}")
            if self._lock is not None:
                # dropped without close(): the lock goes with the object
                self._finalizer = weakref.finalize(self, self._lock.release)
        return self._lock

    def close(self):
        """Give the study folder's lock back (the protocol ended or was left)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def metadata(self, step):
        """What a step's session file records about the protocol (``metadata["protocol"]``)."""
        return {"step": step.index, "steps": len(self.steps), "task": step.task,
                "repetition": step.run, "repetitions": step.repetitions,
                "tasks": list(self.tasks), "study_repetitions": self.repetitions}
