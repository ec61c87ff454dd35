"""``--audio none``: `NullSink`, the `AudioSink` base's own keep-the-schedule behaviour under
its backend's name (the fallback when no sound device works)."""

from __future__ import annotations

from ._base import AudioSink


class NullSink(AudioSink):
    """``--audio none``: the schedule runs and is logged; nothing plays."""

    name = "none"
