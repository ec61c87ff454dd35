"""How close corrected maps come to a simulated patient's latent field: the waterfall arithmetic.

DESIGN.md section 5: a patient trial's *recovery error* is the RMSE of its map against the
latent field over the region an ideal patient's map covers (fixed from the raw trial), and its
*floor* is the ideal patient's own error. A correction (delay, gain, GH calibration, all
together) is judged by the share of the gap (raw - floor) it closes; a corrected error below
the floor is *over-correction*, not success: eq. 2 keeps the maximum of every press drawn
near a cell, so inflated presses (a gain divided out too far, noise) raise the map towards a
field that the fixed eq. 3 widths cannot otherwise reach, and lower the error for the wrong
reason.

The share over several trials is pooled, and counts the distance to the floor on either side:

    share = 1 - mean_i |c_i - f_i| / mean_i |r_i - f_i|

(c corrected, r raw, f floor, over the trials where all three are known). For one trial with
``f <= c <= r`` it is ``(r - c) / (r - f)``; a correction that lands as far below the floor as
the raw map was above it scores 0, further below it is negative (worse than raw), so
inflating a map can never pass for closing the gap. Averaging the errors first would let one
trial's overshoot cancel another's shortfall.

Pure numpy, no I/O: `bullet_therapy.analysis.analyze` reads the files and writes the tables.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["STEPS", "STEP_TITLES", "TARGET_SHARE", "distance_to_floor", "gap_share", "verdict",
           "step_summary", "waterfall", "target_status", "twin_key", "pair_twins"]

#: The corrections of the waterfall, each applied to the raw trial on its own, then together;
#: ``delay_gain`` (both familiarisation corrections, no calibration) is given beside them.
STEPS = ("delay", "gain", "gh", "all", "delay_gain")
STEP_TITLES = {"raw": "raw", "delay": "+ delay", "gain": "+ gain", "gh": "+ GH calibration",
               "all": "all together", "delay_gain": "delay + gain"}
#: Issue 14's target: all corrections together close at least this share of the gap.
TARGET_SHARE = 0.5


def _triples(corrected, raw, floor):
    c, r, f = (np.asarray(x, dtype=float).reshape(-1) for x in (corrected, raw, floor))
    if not (c.shape == r.shape == f.shape):
        raise ValueError("corrected, raw and floor must have one length (one value per trial)")
    ok = np.isfinite(c) & np.isfinite(r) & np.isfinite(f)
    return c[ok], r[ok], f[ok]


def distance_to_floor(errors, floors):
    """Mean absolute distance of recovery errors from their trials' floors (NaN pairs
    left out; NaN if none is left)."""
    e, f = np.asarray(errors, dtype=float).reshape(-1), np.asarray(floors, dtype=float).reshape(-1)
    ok = np.isfinite(e) & np.isfinite(f)
    return float(np.mean(np.abs(e[ok] - f[ok]))) if ok.any() else math.nan


def gap_share(corrected, raw, floor):
    """The share of the gap between raw error and floor that a correction closes (the
    module docstring's pooled form): 1 = at the floor, 0 = no better than raw, < 0 worse;
    NaN without a trial where all three are known, or when raw already sits on the floor."""
    c, r, f = _triples(corrected, raw, floor)
    if len(c) == 0:
        return math.nan
    gap = float(np.mean(np.abs(r - f)))
    if gap == 0.0:
        return math.nan
    return 1.0 - float(np.mean(np.abs(c - f))) / gap


def verdict(corrected, raw, floor):
    """``"unchanged"`` when the corrected errors are the raw ones; else ``"over-correction"``
    when the mean corrected error is below the mean floor (whatever the share), else
    ``"better"`` / ``"worse"`` by the distance to the floor; ``"n/a"`` without a trial where
    all three are known."""
    c, r, f = _triples(corrected, raw, floor)
    if len(c) == 0:
        return "n/a"
    if np.allclose(c, r, rtol=1e-12, atol=1e-15):
        return "unchanged"
    if float(np.mean(c)) < float(np.mean(f)):
        return "over-correction"
    dc, dr = float(np.mean(np.abs(c - f))), float(np.mean(np.abs(r - f)))
    return "better" if dc < dr else "worse"


def step_summary(corrected, raw, floor):
    """One step of a task's waterfall: ``mean`` corrected error, ``share`` of the gap,
    ``verdict``, ``n`` trials scored and ``n_over`` of them individually below their floor."""
    c, r, f = _triples(corrected, raw, floor)
    return {"mean": float(np.mean(c)) if len(c) else math.nan, "share": gap_share(corrected, raw, floor),
            "verdict": verdict(corrected, raw, floor), "n": int(len(c)), "n_over": int(np.sum(c < f))}


def target_status(share, verdict_, target=TARGET_SHARE):
    """Whether a step meets the target share: ``"met"`` (better, share >= target),
    ``"over-correction"`` (reported as such, never as success) or ``"not met"``."""
    if verdict_ == "over-correction":
        return "over-correction"
    ok = verdict_ == "better" and isinstance(share, (int, float)) and math.isfinite(share) and share >= target
    return "met" if ok else "not met"


def waterfall(trials, steps=STEPS, target=TARGET_SHARE):
    """Per task, the waterfall of `step_summary` over its trials.

    ``trials``: dicts with ``task``, ``raw``, ``floor`` and one corrected error per step
    (NaN where a correction could not be made). Returns one dict per task, in first-seen
    order: ``task``, ``n``, ``raw``, ``floor`` (means), ``<step>`` (mean), ``<step>_share``,
    ``<step>_verdict``, ``<step>_n``, ``<step>_n_over``, and ``target`` (`target_status` of
    ``all``)."""
    by_task = {}
    for t in trials:
        by_task.setdefault(str(t["task"]), []).append(t)
    rows = []
    for task, ts in by_task.items():
        raw = np.array([t["raw"] for t in ts], dtype=float)
        floor = np.array([t["floor"] for t in ts], dtype=float)
        ok = np.isfinite(raw) & np.isfinite(floor)
        row = {"task": task, "n": len(ts),
               "raw": float(np.mean(raw[ok])) if ok.any() else math.nan,
               "floor": float(np.mean(floor[ok])) if ok.any() else math.nan}
        for step in steps:
            s = step_summary([t.get(step, math.nan) for t in ts], raw, floor)
            row[step] = s["mean"]
            for k in ("share", "verdict", "n", "n_over"):
                row[f"{step}_{k}"] = s[k]
        if "all" in steps:
            row["target"] = target_status(row["all_share"], row["all_verdict"], target)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- twins

def twin_key(metadata):
    """What a raw trial and its calibrated twin share (same patient, task, seed, side,
    sampling): a string, equal for the two. ``metadata`` is a session file's."""
    return json.dumps([str(metadata.get("participant")), str(metadata.get("task")),
                       metadata.get("task_sha256"), metadata.get("seed"), metadata.get("side"),
                       metadata.get("t_s"), metadata.get("patient")], sort_keys=True)


def pair_twins(trials):
    """Pair each raw trial with its calibrated twin.

    ``trials``: dicts with ``id``, ``key`` (`twin_key`), ``twin`` (bool: the calibrated one)
    and ``order`` (sorting: run, path). Each raw trial takes the first unused twin of its
    key in order (so K repetitions with one seed each pair one to one). Returns ``(pairs
    {raw id: twin id or None}, unpaired twin ids)``."""
    twins = {}
    for t in sorted((t for t in trials if t["twin"]), key=lambda t: t["order"]):
        twins.setdefault(t["key"], []).append(t["id"])
    pairs = {}
    for t in sorted((t for t in trials if not t["twin"]), key=lambda t: t["order"]):
        pool = twins.get(t["key"], [])
        pairs[t["id"]] = pool.pop(0) if pool else None
    return pairs, [i for pool in twins.values() for i in pool]
