"""The participant's button on a keyboard or as an on-screen slider (pure state machines).

The paper's button is a spring-return linear potentiometer (Sec. II-C): 0 % fully extended,
100 % fully pushed in, any level in between held as long as the thumb holds it, and back to 0
the moment it is let go. Both sources here behave the same way. They own no window: the GUI
binds Tk's ``<KeyPress>`` / ``<KeyRelease>`` and mouse events to them and passes the time
of each event; the session loop calls ``read(t)`` once a sample. All times are seconds on one
clock, the one ``read`` is called with (in the GUI: the session time when Tk handles the event).

Keyboard keys (`KeyboardInput`)
-------------------------------

=====================  =========================================================================
key (hold it)          the button
=====================  =========================================================================
``1`` ... ``9``        pressed to 10 % ... 90 %, held while the key is held
``0``                  pressed fully in, 100 %
``Up`` / ``Down``      while a digit is held: the level rises / falls at 10 %/s, and stays where
                       it is when the arrow is let go (a quick tap moves it about 1 %)
release every digit    springs back to 0 (the arrows alone do nothing)
=====================  =========================================================================

Any level is reachable within 1 s: the nearest digit is never more than 5 % away, which the
arrows cover in 0.5 s (e.g. 37 %: hold ``4``, then hold ``Down`` for 0.3 s). When several
digits are held, the one pressed last counts; letting it go falls back to the one still held
(and any arrow offset starts again from that digit's level). The keypad's digits work too.

X's key autorepeat turns a held key into a stream of KeyRelease/KeyPress pairs with the same
(or almost the same) timestamp. A release is therefore held back for `AUTOREPEAT_WINDOW_S`
(40 ms): a press of the same key within it cancels it (the key never went up), otherwise it
takes effect, dated at the release, when ``read`` passes the window. A real release so springs
back at most 40 ms late (four samples at t_s = 0.01 s).

Event times
-----------

Tk hands an event over when its loop gets to it, late by however long the loop was busy
(stepping the simulation). Stamping a key with the time its handler runs would stretch or
shrink how long an arrow was held; `EventClock` puts Tk's own ``event.time`` (the X server's
milliseconds) on the caller's clock instead.

Slider (`SliderInput`)
----------------------

``drag(level, t)`` while the mouse button holds the slider's handle, ``release(t)`` when it
lets go: the slider springs back to 0 **instantly** (a physical spring returns in tens of
milliseconds; a slower on-screen decay would only paint faint clouds into the map).
"""

from __future__ import annotations

import math
import time

from .base import InputSource

__all__ = ["AUTOREPEAT_WINDOW_S", "ARROW_RATE_PER_S", "DIGIT_LEVELS", "KEY_TABLE",
           "KeyboardInput", "SliderInput", "EventClock"]

AUTOREPEAT_WINDOW_S = 0.040
ARROW_RATE_PER_S = 0.10

DIGIT_LEVELS = {str(d): (d if d else 10) / 10 for d in range(10)}
DIGIT_LEVELS.update({f"KP_{d}": DIGIT_LEVELS[str(d)] for d in range(10)})
_ARROWS = {"Up": +1, "KP_Up": +1, "Down": -1, "KP_Down": -1}

# For docs/inputs.md's key table and the GUI's help line: (keys, what they do).
KEY_TABLE = (
    ("1 ... 9", "hold: pressed to 10 % ... 90 %"),
    ("0", "hold: pressed fully in, 100 %"),
    ("Up / Down", "with a digit held: level rises / falls at 10 %/s, stays when let go"),
    ("let go", "springs back to 0"),
)


def _clip01(x):
    return min(max(x, 0.0), 1.0)


def _time(t):
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t: event time must be finite, got {t!r}")
    return t


class KeyboardInput(InputSource):
    """The keyboard as a spring-return button (``--input keyboard``); keys in the module doc.

    >>> k = KeyboardInput()
    >>> k.key_down("4", 0.0); k.key_down("Down", 0.1); k.key_up("Down", 0.4)
    >>> round(k.read(0.5), 3)
    0.37
    >>> k.key_up("4", 5.0); k.key_down("4", 5.0)   # X autorepeat: the key is still held
    >>> round(k.read(5.1), 3)
    0.37
    >>> k.key_up("4", 6.0); k.read(6.01) > 0, k.read(6.05)
    (True, 0.0)
    """

    name = "keyboard"

    def __init__(self, autorepeat_window_s: float = AUTOREPEAT_WINDOW_S,
                 arrow_rate_per_s: float = ARROW_RATE_PER_S):
        self.window = float(autorepeat_window_s)
        self.rate = float(arrow_rate_per_s)
        self._held: list[str] = []        # level keys held, in press order (last one counts)
        self._arrows: set[str] = set()
        self._pending: dict[str, float] = {}   # key -> time of a release not yet believed
        self._offset = 0.0                # arrow offset from the active digit's level ...
        self._t_anchor = 0.0              # ... as of this time

    # -- events --------------------------------------------------------------------------
    def key_down(self, keysym: str, t: float) -> None:
        """A ``<KeyPress>``; ``keysym`` as Tk names it (``"4"``, ``"Up"``, ``"KP_7"``)."""
        t = _time(t)
        if not self._is_ours(keysym):
            return
        self._resolve(t)
        if keysym in self._pending:       # release + press within the window: autorepeat
            del self._pending[keysym]
            return
        if keysym in _ARROWS:
            if keysym not in self._arrows:
                self._advance(t)
                self._arrows.add(keysym)
            return
        if keysym in self._held:          # a repeat press with no release: still held
            return
        self._advance(t)
        self._held.append(keysym)
        self._offset = 0.0

    def key_up(self, keysym: str, t: float) -> None:
        """A ``<KeyRelease>``: held back for the autorepeat window (see the module doc)."""
        t = _time(t)
        if not self._is_ours(keysym):
            return
        self._resolve(t)
        if keysym in self._held or keysym in self._arrows:
            self._pending[keysym] = t

    def release_all(self, t: float) -> None:
        """Everything let go at ``t`` at once (the window lost the focus: no KeyRelease comes)."""
        t = _time(t)
        self._advance(max(t, self._t_anchor))
        self._held.clear()
        self._arrows.clear()
        self._pending.clear()
        self._offset = 0.0

    # -- the InputSource interface -------------------------------------------------------
    def read(self, t: float) -> float:
        """The button's level at ``t``, in [0, 1]."""
        t = _time(t)
        self._resolve(t)
        return self._level(max(t, self._t_anchor))

    @property
    def level_keys_held(self) -> tuple:
        return tuple(self._held)

    # -- the machine ---------------------------------------------------------------------
    @staticmethod
    def _is_ours(keysym):
        return keysym in DIGIT_LEVELS or keysym in _ARROWS

    def _direction(self):
        return sum(_ARROWS[a] for a in self._arrows) if self._held else 0

    def _level(self, t):
        if not self._held:
            return 0.0
        base = DIGIT_LEVELS[self._held[-1]]
        return _clip01(base + self._offset + self._direction() * self.rate * (t - self._t_anchor))

    def _advance(self, t):
        """Fold the arrows' ramp up to ``t`` into the offset (clipped, so that holding Up at
        100 % does not wind up an offset that Down would first have to unwind)."""
        if t <= self._t_anchor:
            return
        if self._held:
            self._offset = self._level(t) - DIGIT_LEVELS[self._held[-1]]
        self._t_anchor = t

    def _resolve(self, t):
        """Releases whose window has passed by ``t`` take effect, each dated at its release."""
        # 1e-9: sample times are k * t_s, a few ulps off; the window must not miss its sample.
        due = sorted((tr, k) for k, tr in self._pending.items() if t - tr >= self.window - 1e-9)
        for tr, k in due:
            del self._pending[k]
            self._advance(tr)
            if k in self._arrows:
                self._arrows.discard(k)
            elif k in self._held:
                self._held.remove(k)
                self._offset = 0.0


class EventClock:
    """Tk event timestamps (``event.time``, ms, wrapping at 2**32) on the caller's clock.

    The offset between the two clocks is the smallest ``clock() - event.time`` seen so far,
    i.e. that of the event handled with the least delay. An event without a time (0, as
    ``event_generate`` makes them) or one that would land more than ``stale_s`` in the past
    (a clock jump) is stamped ``clock()`` now, and the latter restarts the estimate.

    >>> now = [100.0]
    >>> c = EventClock(clock=lambda: now[0])
    >>> c(5000)                    # handled at once: defines the offset
    100.0
    >>> now[0] = 100.5; c(5200)    # handled 0.3 s late: stamped when it happened
    100.2
    """

    def __init__(self, clock=time.monotonic, stale_s: float = 1.0):
        self.clock = clock
        self.stale_s = float(stale_s)
        self._offset = None
        self._last_ms = None
        self._wraps = 0

    def __call__(self, event_time_ms, now=None) -> float:
        now = self.clock() if now is None else float(now)
        ms = int(event_time_ms) & 0xFFFFFFFF
        if ms == 0:
            return now
        if self._last_ms is not None and ms < self._last_ms - 2 ** 31:
            self._wraps += 1
        self._last_ms = ms
        x = (ms + self._wraps * 2 ** 32) / 1000.0
        if self._offset is None or now - x < self._offset:
            self._offset = now - x
        t = x + self._offset
        if t < now - self.stale_s:
            self._offset = now - x
            return now
        return t


class SliderInput(InputSource):
    """An on-screen slider with a spring return (``--input slider``).

    >>> s = SliderInput()
    >>> s.drag(0.6, 1.0); s.read(1.5)
    0.6
    >>> s.release(2.0); s.read(2.0)
    0.0
    """

    name = "slider"

    def __init__(self):
        self._level = 0.0
        self.dragging = False

    def drag(self, level: float, t: float) -> None:
        """The handle is held at ``level`` (clipped to [0, 1]) from ``t`` on."""
        _time(t)
        level = float(level)
        self._level = 0.0 if math.isnan(level) else _clip01(level)
        self.dragging = True

    def release(self, t: float) -> None:
        """The mouse lets go: the slider springs back to 0 at once."""
        _time(t)
        self._level = 0.0
        self.dragging = False

    release_all = release

    def read(self, t: float) -> float:
        _time(t)
        return self._level
