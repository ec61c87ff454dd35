"""From the windows' events to the trial's input: keys, the on-screen slider, focus.

The participant presses keys (`bullet_therapy.devices.inputs.buttons.KeyboardInput`) or drags
the spring slider (`SliderInput`) in either window; each event reaches the input source with
its time on the session clock (Tk's ``event.time`` through an ``EventClock``, never later than
the session clock itself). A serial board needs no events: its reader thread fills its own
slot. Keys typed into a set-up field are the operator's, not the participant's.
"""

from __future__ import annotations

import tkinter as tk

from .setup_panel import input_kind

__all__ = ["InputBridge", "make_source"]

#: Widgets whose keys are text being typed.
TYPING = ("TEntry", "Entry", "TSpinbox", "Spinbox", "TCombobox")


def make_source(spec):
    """The input source the set-up chose (``spec.input``); None for sim (`Trial.open` makes
    the simulated participant from the seed)."""
    kind = input_kind(spec.input)
    if kind == "keyboard":
        from ..devices.inputs.buttons import KeyboardInput
        return KeyboardInput()
    if kind == "slider":
        from ..devices.inputs.buttons import SliderInput
        return SliderInput()
    if kind == "serial":
        from ..devices.inputs.serial import PotentiometerInput
        return PotentiometerInput(spec.input)
    return None


class InputBridge:
    """Forwards ``app``'s (the `OperatorApp`'s) key, slider and focus events to its trial's
    input source. `bind` it to each window; `restart_clock` when the session clock starts or
    resumes."""

    def __init__(self, app):
        self.app = app
        self.event_clock = None

    def bind(self, window):
        window.bind("<KeyPress>", self.key_down, add="+")
        window.bind("<KeyRelease>", self.key_up, add="+")
        window.bind("<FocusOut>", self.focus_out, add="+")

    def restart_clock(self):
        """Learn the X clock's offset afresh (a new trial; the session clock stood still)."""
        from ..devices.inputs.buttons import EventClock
        self.event_clock = EventClock(clock=self.app.driver.session_now)

    def forget_clock(self):
        self.event_clock = None

    def _source(self):
        loop = self.app.loop
        return loop.source if loop is not None else None

    def _typing(self):
        try:
            w = self.app.root.focus_get()
        except (KeyError, tk.TclError):
            return False
        if w is None:
            return False
        return w.winfo_class() in TYPING and str(w.cget("state")) == "normal"

    def _keyboard(self, presses=True):
        """The keyboard input source, if the trial has one: presses count only while the
        trial runs; releases always (a key let go during a pause must not stay held)."""
        src = self._source()
        if not hasattr(src, "key_down") or self.app.driver is None:
            return None
        return src if (self.app.state == "running" or not presses) else None

    def _event_time(self, event):
        now = self.app.driver.session_now()
        if self.event_clock is None:
            return now
        return min(self.event_clock(getattr(event, "time", 0) or 0), now)

    def key_down(self, event):
        kb = self._keyboard()
        if kb is not None and not self._typing():
            kb.key_down(event.keysym, self._event_time(event))

    def key_up(self, event):
        kb = self._keyboard(presses=False)
        if kb is not None and not self._typing():
            kb.key_up(event.keysym, self._event_time(event))

    def focus_out(self, event):
        """A window lost the focus: when neither has it, the keys held are let go (their
        releases would go to another program)."""
        app = self.app

        def check():
            try:
                focused = app.root.focus_get()
            except (KeyError, tk.TclError):
                focused = None
            kb = self._keyboard(presses=False)
            if focused is None and kb is not None:
                kb.release_all(app.driver.session_now())
        if not app.closed:
            app.root.after(30, check)

    def slider_drag(self, level):
        src = self._source()
        if self.app.state == "running" and hasattr(src, "drag"):
            src.drag(level, self.app.driver.session_now())

    def slider_release(self):
        src = self._source()
        if self.app.driver is not None and hasattr(src, "release"):
            src.release(self.app.driver.session_now())
