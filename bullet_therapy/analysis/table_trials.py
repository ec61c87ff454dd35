"""Which trials Table I counts, and under which task (`bullet_therapy.analysis.analyze` asks).

- A trial cut short is not the trial the study planned: when `trial_end.completed` is false
  (ended by a signal, the operator, a protective stop, a hold limit, a crash assembled by
  ``recover``) it is kept out of its row's ``n_trials`` and means, counted in the row's
  ``n_incomplete`` and listed in the report with how it ended and how far it got
  (`split_incomplete`, `incomplete_md`).
- A file from before ``completed`` existed is complete when its last reference lies within
  1 deg of the task's final waypoint (`trial_end.reached_final`). The task is the one the file
  ran (`TaskFinder.task_of`): the task file its ``task_source`` names, or the built-in task of
  its label, whichever has the file's ``task_sha256`` (a file without one, schema /1:
  whichever draws the file's reference map). When neither does (a custom task file since
  moved or changed), the file's own events are the only witness: it is complete when they
  say nothing ended it early (`trial_end.ended_by` gives ``path_end``), and the report says how
  many were judged so.
- A file without ``task_sha256`` (schema /1) is grouped with the task whose reference map it
  carries (`TaskFinder.identity`), not in a row of its own (``A@nohash``).

>>> finder = TaskFinder()
>>> finder.candidates({"task": "A"})[0].name, finder.candidates({"task": "nothing-built-in"})
('A', [])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BadInput
from ..trial_end import completed, ended_by

__all__ = ["TABLE1_COMPLETENESS", "TaskFinder", "Ending", "Incomplete", "ending", "split_incomplete",
           "incomplete_md"]

#: Table I's column after every other (DESIGN.md section 7): trials of the row cut short.
TABLE1_COMPLETENESS = ("n_incomplete",)
#: A reference map drawn from a task matches a file's when no cell differs by more than this.
MAP_TOLERANCE = 1e-6


class TaskFinder:
    """The task a session file ran, loaded at most once per source within one analysis (a
    task file edited between two analyses is read afresh by the next)."""

    def __init__(self):
        self._tasks = {}
        self._maps = {}

    def _load(self, key):
        if key not in self._tasks:
            from ..tasks import load_task

            try:
                self._tasks[key] = load_task(key)
            except (BadInput, OSError, ValueError):
                self._tasks[key] = None        # moved, changed into something else, unreadable
        return self._tasks[key]

    def candidates(self, metadata):
        """The tasks a file may have run: the file ``task_source`` names, then the built-in
        task of its label."""
        from ..tasks import BUILTIN_TASKS

        keys = []
        source = metadata.get("task_source")
        if isinstance(source, str) and source and source not in BUILTIN_TASKS:
            keys.append(source)
        label = str(metadata.get("task"))
        if label in BUILTIN_TASKS:
            keys.append(label)
        return [t for t in (self._load(k) for k in keys) if t is not None]

    def _draws(self, task, session):
        """Whether ``task``'s reference map, on the file's grid, is the file's."""
        if not task.has_reference:
            return False
        ar = session.ar_deg
        resolution = float(session.metadata.get("resolution_deg") or (ar[1] - ar[0] if len(ar) > 1 else 4.0))
        widths = tuple(float(w) for w in session.metadata.get("widths_deg", (60.0, 25.0, 25.0)))
        key = (task.sha256, resolution, widths)
        if key not in self._maps:
            self._maps[key] = task.reference_map(resolution, widths).values
        ref = self._maps[key]
        return ref.shape == session.reference_map.shape and bool(
            np.max(np.abs(ref - session.reference_map), initial=0.0) <= MAP_TOLERANCE)

    def task_of(self, session):
        """The task the file ran (its ``task_sha256``, or for a file without one the reference
        map it carries), or None when none of `candidates` is it."""
        sha = session.metadata.get("task_sha256")
        for task in self.candidates(session.metadata):
            same = (task.sha256 == sha) if isinstance(sha, str) else self._draws(task, session)
            if same:
                return task
        return None

    def identity(self, session):
        """The task definition Table I groups the file by: its ``task_sha256``, or for a file
        without one that of the task whose reference map it carries (None: not found)."""
        sha = session.metadata.get("task_sha256")
        if isinstance(sha, str):
            return sha
        task = self.task_of(session)
        return None if task is None else task.sha256


@dataclass
class Ending:
    """How a trial ended and whether it counts; ``judged``: from what (``recorded``: the file's
    own ``completed``; ``final waypoint``: its last reference against the task's; ``events``:
    the task was not found, only the file's events were). ``ended_by_recorded``: the file has
    the key (else `trial_end.ended_by` derived it from its events)."""

    completed: bool
    ended_by: str
    t_end_s: float
    duration_s: float
    judged: str
    ended_by_recorded: bool = True

    @property
    def ended_by_shown(self):
        """``ended_by`` as the report says it: derived ones say so, and a file whose events name
        no ending (but whose reference stopped short) says nothing was recorded."""
        if self.ended_by_recorded:
            return self.ended_by
        return "not recorded" if self.ended_by == "path_end" else f"{self.ended_by} (from its events)"


@dataclass
class Incomplete:
    """A trial kept out of Table I: its row and file, and how it ended."""

    row: str
    session: object
    ending: Ending


def _number(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else math.nan


def ending(session, finder):
    """`Ending` of one session file (see the module docstring)."""
    meta = session.metadata
    by = ended_by(meta)
    t_end = float(session.t[-1]) if len(session.t) else 0.0
    duration = _number(meta.get("duration_s"))
    recorded = meta.get("ended_by") is not None
    if meta.get("completed") is not None:
        return Ending(bool(meta["completed"]), by, t_end, duration, "recorded", recorded)
    task = finder.task_of(session)
    if task is not None:
        done = completed(meta, session.alpha_ref_deg, task.waypoints_deg[-1])
        return Ending(done, by, t_end, duration if math.isfinite(duration) else task.duration_s,
                      "final waypoint", recorded)
    return Ending(by == "path_end", by, t_end, duration, "events", recorded)


def split_incomplete(groups, finder):
    """``(groups of the complete trials, [Incomplete], [sessions judged complete from their
    events alone])`` from Table I's ``{row: [sessions]}``; every row stays, empty when all its
    trials were cut short."""
    kept, incomplete, by_events = {}, [], []
    for row, sessions in groups.items():
        kept[row] = []
        for s in sessions:
            e = ending(s, finder)
            if e.completed:
                kept[row].append(s)
                if e.judged == "events":
                    by_events.append(s)
            else:
                incomplete.append(Incomplete(row, s, e))
    return kept, incomplete, by_events


def incomplete_md(incomplete, by_events, shown):
    """The report's lines about trials kept out of Table I (nothing when there are none);
    ``shown(path)``: a file as the report names it."""
    lines = []
    if incomplete:
        lines += ["", f"Kept out of Table I: {len(incomplete)} incomplete trial(s), the task's path not "
                  "delivered to its end (`completed` false; counted in `n_incomplete`):", "",
                  "| file | row | ended by | ended at | of |", "|---|---|---|---|---|"]
        for x in incomplete:
            e = x.ending
            of = f"{e.duration_s:.1f} s" if math.isfinite(e.duration_s) else "n/a"
            lines.append(f"| `{shown(x.session.path)}` | {x.row} | {e.ended_by_shown} | {e.t_end_s:.1f} s | {of} |")
    if by_events:
        lines += ["", f"{len(by_events)} trial(s) from before `completed` was recorded whose task was not "
                  "found (neither their `task_source` nor a built-in task has their definition): counted "
                  "as complete because their events say nothing ended them early:", ""]
        lines += [f"- `{shown(s.path)}`" for s in by_events]
    return lines
