"""How a trial ended, and whether it counts as complete (DESIGN.md section 3: ``ended_by``,
``completed``).

A trial cut short is still data, but it is not the trial the study planned: Table I keeps it
out (``n_incomplete``), and resume reruns only the trials that nobody chose to end (a signal,
or a crash assembled by ``recover``). A trial ended by a protective stop, a hold limit or a
held region is a result about that person: kept, counted, never rerun.

Files written before these keys existed are read the same way: how they ended is derived from
their events (the loop logged ``trial_ended`` with the signal's name, ``protective_stop``,
``hold_timeout`` / ``hold_limit``, ``recovered``), and they are complete when the robot's
reference reached the task's final waypoint (`reached_final`).
"""

from __future__ import annotations

import math

__all__ = ["ENDED_BY", "RERUN", "FINAL_TOLERANCE_DEG", "ended_by", "completed", "reached_final",
           "needs_rerun"]

#: Every value of ``ended_by``, as DESIGN.md section 3 lists them.
ENDED_BY = ("path_end", "operator_end", "stop", "signal", "hold_limit", "hold_region", "fault")
#: Endings that nobody chose: resume and the GUI protocol run such a trial again.
RERUN = ("signal", "fault")
#: A file without ``completed`` is complete when its last reference lies this close to the
#: task's final waypoint (deg, the largest of the three axes' differences).
FINAL_TOLERANCE_DEG = 1.0

# What the loop logged before ``ended_by`` existed, newest reason last.
_EVENT_ENDINGS = {"protective_stop": "stop", "hold_timeout": "hold_limit", "hold_limit": "hold_limit",
                  "hold_region": "hold_region"}


def ended_by(metadata):
    """``metadata["ended_by"]`` when the file has it; otherwise derived from its events.

    >>> ended_by({"ended_by": "stop"})
    'stop'
    >>> ended_by({"events": [{"t": 0.9, "kind": "trial_ended", "detail": "SIGTERM"}]})
    'signal'
    >>> ended_by({"events": [{"t": 3.0, "kind": "trial_ended", "detail": "by the operator"}]})
    'operator_end'
    >>> ended_by({"events": [{"t": 2.0, "kind": "trial_ended", "detail": "by the SIGTERM"}]})   # the GUI's
    'signal'
    >>> ended_by({"recovered": True, "events": []})
    'fault'
    >>> ended_by({"events": []})
    'path_end'
    """
    value = metadata.get("ended_by")
    if value is not None:
        return str(value)
    if metadata.get("recovered"):
        return "fault"
    for event in reversed(list(metadata.get("events") or [])):
        if not isinstance(event, dict):
            continue
        kind = event.get("kind")
        if kind == "trial_ended":
            detail = str(event.get("detail", ""))
            return "signal" if detail.startswith(("SIG", "by the SIG")) else "operator_end"
        if kind in _EVENT_ENDINGS:
            return _EVENT_ENDINGS[kind]
    return "path_end"


def reached_final(alpha_ref_deg, final_waypoint_deg, tolerance_deg=FINAL_TOLERANCE_DEG):
    """Whether the last logged reference lies within ``tolerance_deg`` of the final waypoint
    on every axis (a file with no finite sample never does).

    >>> reached_final([[0, 0, 90], [0, 59.5, 90]], [0, 60, 90])
    True
    >>> reached_final([[0, 0, 90], [0, 30, 90]], [0, 60, 90])
    False
    """
    rows = [row for row in alpha_ref_deg if all(math.isfinite(float(v)) for v in row)]
    if not rows:
        return False
    return all(abs(float(a) - float(b)) <= tolerance_deg for a, b in zip(rows[-1], final_waypoint_deg))


def completed(metadata, alpha_ref_deg=None, final_waypoint_deg=None):
    """``metadata["completed"]`` when the file has it; otherwise `reached_final` (False when
    the final waypoint is not known). A trial that is run again (`needs_rerun`: a signal, or
    a crash assembled by ``recover``, whose journal header never says how it ended) is never
    complete, wherever its reference got to: its rerun is the trial that counts.

    >>> completed({"completed": False}, [[0, 60, 90]], [0, 60, 90])
    False
    >>> completed({}, [[0, 60, 90]], [0, 60, 90])
    True
    >>> completed({"recovered": True}, [[0, 60, 90]], [0, 60, 90])
    False
    """
    value = metadata.get("completed")
    if value is not None:
        return bool(value)
    if alpha_ref_deg is None or final_waypoint_deg is None or needs_rerun(metadata):
        return False
    return reached_final(alpha_ref_deg, final_waypoint_deg)


def needs_rerun(metadata):
    """Whether resume (or the GUI protocol) runs this trial again: it ended by a signal or a
    crash, not by anyone's decision or the person's discomfort.

    >>> needs_rerun({"ended_by": "signal"}), needs_rerun({"ended_by": "hold_limit"})
    (True, False)
    """
    return ended_by(metadata) in RERUN
