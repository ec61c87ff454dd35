"""Scores of a trial (paper Sec. III-D, DESIGN.md section 5). Pure numpy; NaN samples are ignored.

>>> intensity_score([0.0, 0.5, 1.0], [0.0, 0.5, 0.7])
0.17320508075688776
"""

from __future__ import annotations

import math

import numpy as np

#: Cells where neither map exceeds this are outside the support and not scored.
SUPPORT_THRESHOLD = 0.01
#: Lags searched by `response_delay`, s.
MAX_DELAY_S = 5.0


def _rmse(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"cannot compare arrays of shapes {a.shape} and {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    if not np.any(ok):
        return float("nan")
    return float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2)))


def intensity_score(reference, response):
    """RMSE between the reference intensity and the participant's input over a trial.

    Samples where either is NaN (no reference, a faulted input) are left out; NaN if none is
    left.
    """
    return _rmse(reference, response)


def map_score(drawn, reference, threshold=SUPPORT_THRESHOLD):
    """RMSE between the drawn and the reference map over their support.

    The support is every cell where either map exceeds ``threshold`` (the paper evaluates
    "regions of the maps where either was non-zero"); NaN when the support is empty.
    """
    drawn = np.asarray(drawn, dtype=float)
    reference = np.asarray(reference, dtype=float)
    if drawn.shape != reference.shape:
        raise ValueError(f"map shapes differ: drawn {drawn.shape}, reference {reference.shape}")
    support = (drawn > threshold) | (reference > threshold)
    return _rmse(drawn[support], reference[support])


def response_delay(t, reference, response, max_delay_s=MAX_DELAY_S):
    """The participant's response delay, s: the lag in [0, max_delay_s], in whole samples,
    that minimises the RMSE between ``response(t + lag)`` and ``reference(t)``.

    Assumes uniform sampling (the session's t_s). Every lag is scored over the same
    reference window (the trial less its last ``max_delay_s``, or less its second half if it
    is shorter than twice that), so that a lag is not favoured for comparing fewer samples.
    NaN samples are ignored; ties go to the shorter lag; NaN when no lag can be scored.
    """
    t = np.asarray(t, dtype=float)
    ref = np.asarray(reference, dtype=float)
    res = np.asarray(response, dtype=float)
    if not (t.shape == ref.shape == res.shape) or t.ndim != 1:
        raise ValueError("response_delay: t, reference and response must be 1-D of one length")
    n = len(t)
    if n < 2:
        return float("nan")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise ValueError("response_delay: t must increase")
    max_lag = min(int(round(max_delay_s / dt)), n // 2)
    window = n - max_lag
    b = ref[:window]
    best, best_lag = np.inf, None
    for k in range(max_lag + 1):
        a = res[k:k + window]
        ok = np.isfinite(a) & np.isfinite(b)
        if not np.any(ok):
            continue
        err = np.mean((a[ok] - b[ok]) ** 2)
        if err < best - 1e-15:
            best, best_lag = err, k
    return float("nan") if best_lag is None else best_lag * dt


def mean_std(values):
    """Mean and sample standard deviation (ddof = 1) of the finite values (Table I)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")


def familiarisation_summary(t, level, press, explore_s, level_s, levels):
    """How a participant's presses relate to the beep rate, from a familiarisation trial.

    ``level`` is the level played at each sample (NaN while exploring). Returns a dict:
    ``delay_s`` (`response_delay` over the played levels), ``pressed`` (the median press over
    the second half of each level's block, where the press has settled), and ``gain`` (the
    least-squares slope through the origin of pressed against played: 1 is a perfect match,
    the paper's participants pressed less than they heard).
    """
    t = np.asarray(t, dtype=float)
    level = np.asarray(level, dtype=float)
    press = np.asarray(press, dtype=float)
    playing = np.isfinite(level)
    delay = response_delay(t[playing], level[playing], press[playing]) if playing.sum() > 2 else float("nan")
    pressed = []
    for k in range(len(levels)):
        start = explore_s + k * level_s
        block = (t >= start + 0.5 * level_s) & (t < start + level_s) & np.isfinite(press)
        pressed.append(float(np.median(press[block])) if block.any() else float("nan"))
    lv, pr = np.asarray(levels, dtype=float), np.asarray(pressed)
    ok = np.isfinite(pr)
    denom = float(np.sum(lv[ok] ** 2))
    gain = float(np.sum(lv[ok] * pr[ok]) / denom) if denom > 0 else float("nan")

    def plain(x):   # JSON has no NaN: a level never played (a trial ended early) is null
        return x if math.isfinite(x) else None

    return {"delay_s": plain(delay), "gain": plain(gain), "levels": [float(v) for v in levels],
            "pressed": [plain(v) for v in pressed]}
