"""The participant's button: every source gives the session loop one intensity per sample.

An input source is any object with

- ``name``: what ``--input`` called it (``sim``, ``keyboard``, ``slider``, ``serial:PORT``);
- ``observe(t, i_ref, new_onsets)``: called every sample with what the participant is being
  played (only a simulated participant listens);
- ``read(t) -> float``: the intensity in [0, 1] now, or NaN while the device is faulted (a
  faulted input draws nothing into the map, and the sample is logged as NaN);
- ``healthy -> bool``: False while faulted;
- ``poll_events() -> list[(kind, detail)]``: what happened to the device since the last call
  (``input_fault``, ``input_restored``), which the session loop logs as events;
- ``close()``.

`InputSource` gives the do-nothing parts; a device overrides what it needs.
"""

from __future__ import annotations

from .participant import ParticipantModel, SimulatedParticipant


class InputSource:
    """Base of the input sources: healthy, silent, nothing to close."""

    name = "input"

    @property
    def healthy(self):
        return True

    def observe(self, t, i_ref, new_onsets):
        pass

    def read(self, t):
        raise NotImplementedError  # every source says what its intensity is

    def poll_events(self):
        return []

    def close(self):
        pass


class SimInput(InputSource):
    """The simulated participant behind the input interface (``--input sim``)."""

    name = "sim"

    def __init__(self, model=None, seed=0):
        self.participant = SimulatedParticipant(model or ParticipantModel(), seed=seed)
        self._heard = []

    def observe(self, t, i_ref, new_onsets):
        self._heard.extend(new_onsets)

    def read(self, t):
        heard, self._heard = self._heard, []
        return self.participant.step(t, heard)
