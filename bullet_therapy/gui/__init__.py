"""The Tk front end: the operator's and the participant's windows.

``bullet-therapy gui [trial options] [--autostart]`` (= ``python run_app.py``) opens them:

- `operator_window.OperatorApp`: the operator's window (set-up, the map being drawn and
  the task's reference map, live panels, the 3-D view, Start / Pause / End trial / Save and the
  protective STOP), coordinating its parts: `header`, `setup_panel`, `compare_panel`,
  `protocol_panel` (the study protocol; its steps are `protocol`'s), `maps_panel`,
  `live_panel`, `input_bridge` (events to the trial's input), `frame_scheduler` (when to
  redraw, Tk-free) and `recovery_offer`; the trial itself is `controller`'s;
- `participant_window.ParticipantWindow`: the participant's monitor (their input, their
  shoulder state and the robot's path; never the map);
- `rate_meter.RateMeter`: how often the window does something (frames drawn, images put); the
  trial itself is paced by `bullet_therapy.trials.pacing.RealtimeDriver`, from Tk's ``after()``;
- `map_view`, `widgets`: drawing.

`run` is what ``bullet_therapy.commands.app.run_gui`` calls when there is a display. Installed as
``bullet_therapy.gui``: the only package that imports tkinter.
"""

from __future__ import annotations


__all__ = ["run", "NoDisplay"]


class NoDisplay(RuntimeError):
    """No window can be opened (no display, no Tk); the message says why."""



def run(spec, autostart=False, say=None):
    """Open the windows for the `bullet_therapy.trials.trial.TrialSpec` ``spec`` (the set-up starts
    from it) and run until they close.

    ``say(text, stream)`` (``stream`` "stdout" or "stderr") gets, as they happen, the lines for
    the terminal: each saved file's summary line (stdout); with ``autostart``, which shows no
    dialogs, what a dialog would say; the audio's fallback; an internal error's traceback; the
    file saved after a signal. The window prints nothing itself: the command prints these.

    Returns the exit status: 0 after Ctrl+Q or a closed window (every trial saved), 2 when
    ``autostart`` could not start the trial (bad task, unreachable path, no board), 4 when a
    trial could not be saved (the message names where its data is), 130 / 143 after SIGINT /
    SIGTERM (the trial saved first), 1 after an internal error (the robot was made compliant
    and the trial saved first). Raises `NoDisplay` when no window can be opened.
    """
    try:
        import tkinter as tk
        root = tk.Tk(className="bullet_therapy")
    except Exception as e:  # noqa: BLE001 - no display, no Tk: the caller falls back
        raise NoDisplay(str(e).splitlines()[0] if str(e) else type(e).__name__) from None
    from .operator_window import OperatorApp

    app_ = OperatorApp(spec, root=root, autostart=autostart, say=say)
    return app_.run()
