"""A simulated study replayed offline on a recorded robot path (pure numpy, no simulation).

In therapy mode the participant's press never moves the robot, and the simulated robot and
arm are deterministic, so every trial of a task runs along the same estimated path
``alpha_hat(t)``. Given that path once (recorded from a real trial), a trial of participant
``k``, repetition ``r`` of a seeded study is exactly: the reference intensity heard along the
path, ``i_ref(alpha_hat(t))``, the participant's press from `participant.respond` with the
study's own model and seed (`participant.Cohort`, `participant.trial_seed`), and the map drawn
from the press with eqs. 2-4. That is what the participant model is fitted on
(``bench/fit_participant.py``) and how what-if tables are made (``bench/sensitivity.py``)
in seconds instead of minutes of physics.

>>> import numpy as np
>>> from bullet_therapy.tasks import load_task
>>> task = load_task("A")
>>> t = np.arange(0.0, task.path_duration_s, 0.01)
>>> trials = replay_cohort(task, t, task.alpha_ref(t), participants=1, repetitions=1, maps=False)
>>> sorted(trials[0])[:4]
['delay_s', 'intensity', 'intensity_score', 'participant']
"""

from __future__ import annotations

import numpy as np

from .discomfort_map import WIDTHS_DEG, DiscomfortMap
from .metrics import (SUPPORT_THRESHOLD, intensity_score, map_score, map_score_layer,
                      response_delay)
from .participant import Cohort, respond, trial_seed
from .tasks import trilinear

__all__ = ["replay_cohort", "cohort_means"]


def replay_cohort(task, t, alpha_hat_deg, study_seed=0, participants=10, repetitions=5,
                  population=None, maps=True, resolution_deg=4.0, widths_deg=WIDTHS_DEG,
                  threshold=SUPPORT_THRESHOLD):
    """Every trial of ``task`` in a seeded study, replayed on the path ``(t, alpha_hat_deg)``.

    Participant ``k`` (1..participants) is ``Cohort(study_seed, population).model(k)``,
    repetition ``r`` is run with ``trial_seed(study_seed, k, task.label, r)``: the models and
    seeds `bullet_therapy.study.plan` gives the same trials. Returns one dict per trial:
    ``participant``, ``repetition``, ``intensity``, ``reference_intensity``,
    ``intensity_score``, ``delay_s`` and, with ``maps``, ``map``, ``map_score``,
    ``map_score_layer``.
    """
    t = np.asarray(t, dtype=float)
    alpha = np.asarray(alpha_hat_deg, dtype=float)
    ref = task.reference_map(resolution_deg, widths_deg)

    i_ref = trilinear(ref.values, ref.axes, alpha)
    cohort = Cohort(study_seed, population)
    out = []
    for k in range(1, participants + 1):
        model = cohort.model(k)
        for r in range(1, repetitions + 1):
            x, _ = respond(t, i_ref, model, seed=trial_seed(study_seed, k, task.label, r))
            trial = {"participant": k, "repetition": r, "intensity": x, "reference_intensity": i_ref,
                     "intensity_score": intensity_score(i_ref, x),
                     "delay_s": response_delay(t, i_ref, x)}
            if maps:
                drawn = DiscomfortMap.from_samples(alpha, x, resolution_deg, widths_deg).values
                trial["map"] = drawn
                trial["map_score"] = map_score(drawn, ref.values, threshold)
                trial["map_score_layer"] = map_score_layer(drawn, ref.values, ref.axes[0], threshold)
            out.append(trial)
    return out


def cohort_means(trials, keys=("intensity_score", "delay_s", "map_score", "map_score_layer")):
    """Mean and sample sd (ddof = 1) over trials of each key present: ``{key: (mean, sd)}``."""
    from .metrics import mean_std

    return {k: mean_std([tr[k] for tr in trials]) for k in keys if trials and k in trials[0]}
