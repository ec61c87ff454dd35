"""A recorded trial played back: its map grows again, sample by sample, from its own log.

Pure (no window): `Replay` turns a session file into what the replay window draws at any
session time, rebuilding the map with eqs. 2-4 from ``alpha_hat_deg`` and the intensity at
``t + delay_compensation_s`` (DESIGN.md section 3), so that at the end it is the file's map.
"""

from __future__ import annotations

import numpy as np

from ..compensation import drawn_intensity
from ..discomfort_map import DiscomfortMap
from ..storage.session_file import SessionFileError, read_session


class Replay:
    """Play back ``session`` (a `session_file.Session` or a path to one): `advance_to(t)`
    draws every sample up to session time t into `map`; `last` is the newest sample.

    A file the reader refuses (`session_file.read_session`: levels outside [0, 1], time
    stamps that repeat, a press without a state, a grid step of 0), or whose grid replay
    cannot redraw, is a `session_file.SessionFileError` here, before any window opens."""

    def __init__(self, session):
        s = read_session(session) if not hasattr(session, "arrays") else session
        self.session = s
        meta = s.metadata
        ar = np.asarray(s.ar_deg)
        resolution = float(meta.get("resolution_deg", ar[1] - ar[0] if len(ar) > 1 else 4.0))
        widths = tuple(meta.get("widths_deg", (60.0, 25.0, 25.0)))
        self.map = DiscomfortMap(resolution, widths)
        if self.map.shape != s.map.shape:
            # a grid of its own (not the map's span): nothing to redraw it on
            raise SessionFileError(s.path, "map", f"grid {s.map.shape} is not the {self.map.shape} grid of "
                                                  f"{resolution:g} deg that replay redraws the map on")
        self.reference = DiscomfortMap(resolution, widths)
        self.reference.values[...] = s.reference_map
        self.t = np.asarray(s.t, dtype=float)
        self.intensity = drawn_intensity(s.arrays, meta)     # with the file's compensation
        self.k = 0                     # samples drawn so far
        self.last = {}

    @property
    def duration_s(self):
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def done(self):
        return self.k >= len(self.t)

    def advance_to(self, t):
        """Draw every sample up to session time ``t``; returns how many were drawn."""
        s, n0 = self.session, self.k
        while self.k < len(self.t) and self.t[self.k] <= t + 1e-9:
            k = self.k
            i = float(self.intensity[k])
            if i == i:
                self.map.update(s.alpha_hat_deg[k], i)
            self.last = {"t": float(self.t[k]), "alpha_hat": s.alpha_hat_deg[k], "alpha_ref": s.alpha_ref_deg[k],
                         "intensity": float(s.intensity[k]), "reference_intensity": float(s.reference_intensity[k])}
            self.k += 1
        return self.k - n0

    def history(self, t_from, t_to):
        """``(t, intensity, reference)`` of the samples in [t_from, t_to] (the strip chart)."""
        lo, hi = np.searchsorted(self.t, [t_from, t_to + 1e-9])
        s = self.session
        return self.t[lo:hi], s.intensity[lo:hi], s.reference_intensity[lo:hi]
