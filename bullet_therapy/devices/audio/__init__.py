"""Playing the beep law (paper eq. 8) on a sound device, into a WAV track, or nowhere.

:mod:`bullet_therapy.beeps` decides *when* beeps start (`BeepScheduler`) and *what* they sound
like (`beep_waveform`); this module only plays them, on the audio **sample clock** where the
backend has one, never with ``sleep`` or Tk's ``after()`` timing the tone.

The sink interface and what the backends share are in ``_base.py``; each backend is one
module, ``backend_<name>.py``; this module chooses one (`open_audio`).

Backends
--------

- ``sounddevice``: a PortAudio callback stream; the callback mixes each beep into the output
  buffer at the exact frame ``frame0 + round(onset * rate)``: sample-accurate.
- ``simpleaudio``: one ``play_buffer`` (a new ALSA stream) per beep, started by a timer thread
  ahead of its onset by the measured start-up latency; it measures when each beep actually
  finished to report the jitter it gets.
- ``wav``: renders the trial's track (sample 0 = session time 0) with
  `beeps.render_track` / `write_wav` on `close` (or `WavSink.save`).
- ``none``: the schedule still runs and is logged; nothing plays.

A live backend plays in real time: give it a trial paced to the wall clock (the GUI,
``--realtime``), not a headless run that goes faster than real time.

Example
-------
>>> sink, message = open_audio("none")
>>> sink.schedule([0.0], None); sink.schedule([], 1.6); sink.schedule([1.6], None)
>>> sink.onsets_scheduled, sink.sounding(0.1), sink.sounding(0.5)
([0.0, 1.6], True, False)
>>> sink.close()
"""

from __future__ import annotations

from ...errors import BadInput
from . import backend_simpleaudio, backend_sounddevice
from ._base import SCHEDULING_MARGIN_S, AudioSink, Jitter, _check_volume
from .backend_none import NullSink
from .backend_simpleaudio import SimpleaudioSink
from .backend_sounddevice import SounddeviceSink
from .backend_wav import WavSink, write_wav

__all__ = [
    "BACKENDS",
    "SCHEDULING_MARGIN_S",
    "Jitter",
    "AudioSink",
    "NullSink",
    "WavSink",
    "SounddeviceSink",
    "SimpleaudioSink",
    "open_audio",
    "write_wav",
]

BACKENDS = ("auto", "sounddevice", "simpleaudio", "wav", "none")

_INSTALL_HINT = ('pip install "bullet-therapy[audio]" or pip install sounddevice, with '
                 "sudo apt-get install libportaudio2")


def open_audio(choice: str = "auto", wav_path=None, *, volume: float = 1.0,
               lead_s: float | None = None, **backend_options):
    """The audio sink for ``--audio CHOICE``, and a one-line message for stderr (or None).

    Parameters
    ----------
    choice : {"auto", "sounddevice", "simpleaudio", "wav", "none"}
        ``auto`` takes the first of sounddevice, simpleaudio that imports *and* opens a
        device, else ``none`` with a message saying why and how to get sound. A backend
        named explicitly that cannot work raises `BadInput` (one line: why, and the fix).
    wav_path : path, optional
        Where the ``wav`` sink writes its track on `close` (it may also be set later as
        ``sink.path``).
    volume : float
        Initial volume, 0-1.
    lead_s : float, optional
        Session-time-to-sound delay of a live backend (default: its latency + 0.1 s).

    Returns
    -------
    (AudioSink, str or None)

    >>> open_audio("wav")[0].name
    'wav'
    """
    volume = _check_volume(volume)
    if choice == "none":
        return NullSink(volume), None
    if choice == "wav":
        return WavSink(wav_path, volume=volume, **backend_options), None
    if choice == "sounddevice":
        sink, why = backend_sounddevice.open_sink(volume, lead_s, **backend_options)
    elif choice == "simpleaudio":
        sink, why = backend_simpleaudio.open_sink(volume, lead_s, **backend_options)
    elif choice == "auto":
        reasons = []
        for backend, opener in (("sounddevice", backend_sounddevice.open_sink),
                                ("simpleaudio", backend_simpleaudio.open_sink)):
            sink, why = opener(volume, lead_s)
            if sink is not None:
                return sink, None
            reasons.append(f"{backend}: {why[0]}")
        return NullSink(volume), (f"audio: no sound, the beeps are only scheduled and logged "
                                  f"({'; '.join(reasons)}); for sound: a sound card, and "
                                  f"{_INSTALL_HINT} (or libasound2-dev for simpleaudio)")
    else:
        raise BadInput(f"--audio {choice}: unknown backend (expected one of {', '.join(BACKENDS)})")
    if sink is None:
        raise BadInput(f"--audio {choice}: {why[0]}; fix: {why[1]} (or use --audio wav or none)")
    return sink, None
