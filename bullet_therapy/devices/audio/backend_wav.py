"""``--audio wav``: the trial's beeps rendered into a WAV track (sample 0 = session time 0)
with `bullet_therapy.beeps.render_track`, written on `WavSink.close` or `WavSink.save`."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np

from ...beeps import BEEP_S, SAMPLE_RATE, check_audio_args, render_track
from ...storage.atomic import atomic_file
from ._base import AudioSink


def write_wav(path, track, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write an int16 mono track as a 16-bit PCM WAV file, atomically; returns the path.

    The file appears complete or not at all: it is written beside its final name and moved
    into place, so a crash never leaves a truncated WAV that players half-read.
    """
    path = Path(path)
    sample_rate, _ = check_audio_args(sample_rate, 1.0)
    track = np.asarray(track)
    if track.ndim != 1 or track.dtype != np.int16:
        raise ValueError(f"{path}: track: expected a 1-D int16 array, got {track.dtype} {track.shape}")
    with atomic_file(path, "wb") as f:
        with wave.open(f, "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(sample_rate)
            w.writeframes(track.astype("<i2").tobytes())
    return path


class WavSink(AudioSink):
    """``--audio wav``: the trial's beeps as a WAV track whose sample 0 is session time 0.

    Each beep is rendered at the volume in effect when it was first scheduled (0 if muted).
    ``path`` may be given late (the session file's name is fixed when it is written):
    `close` writes to ``path`` if set, `save` to any path.
    """

    name = "wav"

    def __init__(self, path=None, sample_rate: int = SAMPLE_RATE, volume: float = 1.0):
        super().__init__(volume)
        self.path = None if path is None else Path(path)
        self.sample_rate = int(sample_rate)
        self._gains: list[tuple[float, float]] = []
        self.written: Path | None = None

    def _enqueue(self, onset):
        # Volumes to 0.1 %: one render_track pass per distinct volume stays cheap.
        self._gains.append((onset, 0.0 if self._muted else round(self._volume, 3)))

    def render(self, duration_s: float | None = None) -> np.ndarray:
        """The int16 track, ``duration_s`` long (default: to the end of the last beep)."""
        if duration_s is None:
            duration_s = max((o for o, _ in self._gains), default=-BEEP_S) + BEEP_S
        sr = self.sample_rate
        track = np.zeros(int(round(duration_s * sr)), dtype=np.int32)
        for gain in sorted({g for _, g in self._gains if g > 0}):
            group = [o for o, g in self._gains if g == gain]
            track += render_track(group, duration_s, sr, gain)
        rendered = [o for o, _ in sorted(self._gains) if 0 <= round(o * sr) < track.size]
        self.onsets_played = rendered
        self._errors = [round(o * sr) / sr - o for o in rendered]
        return np.clip(track, -32768, 32767).astype(np.int16)

    def save(self, path, duration_s: float | None = None) -> Path:
        self.written = write_wav(path, self.render(duration_s), self.sample_rate)
        return self.written

    def _close(self, duration_s):
        if self.path is not None and self.written is None:
            self.save(self.path, duration_s)
