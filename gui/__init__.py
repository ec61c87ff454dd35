"""The Tk front end: the operator's and the participant's windows.

``bullet-therapy gui [trial options] [--autostart]`` (= ``python run_app.py``) opens them:

- `gui.operator_window.OperatorApp`: the operator's window (set-up, the map being drawn and
  the task's reference map, live panels, the 3-D view, Start / Pause / End trial / Save and the
  protective STOP) and the controller of the trial;
- `gui.participant_window.ParticipantWindow`: the participant's monitor (their input, their
  shoulder state and the robot's path; never the map);
- `gui.runner.RealtimeDriver`: the session loop paced to the wall clock from Tk's ``after()``;
- `gui.map_view`, `gui.widgets`: drawing.

`run` is what ``bullet_therapy.app.run_gui`` calls when there is a display.
"""

from __future__ import annotations

import os
import sys

__all__ = ["run", "main"]


def run(args):
    """Open the windows for the parsed ``gui`` options and run until they close.

    Returns the exit status: 0 after Ctrl+Q or a closed window (every trial saved), 2 when
    ``--autostart`` could not start the trial (bad task, unreachable path, no board), 1 after
    an internal error (the robot was made compliant and the trial saved first).
    Without a usable display it says so on stderr and runs the headless demo trial instead.
    """
    try:
        import tkinter as tk
        root = tk.Tk(className="bullet_therapy")
    except Exception as e:  # noqa: BLE001 - no display, no Tk: the headless fallback
        from bullet_therapy import app

        print(f"bullet-therapy: cannot open a window ({str(e).splitlines()[0] if str(e) else e}): "
              "running a headless demo trial instead", file=sys.stderr)
        args.headless = True
        os.makedirs(args.out, exist_ok=True)
        return app.run_trial(args)
    from .operator_window import OperatorApp

    app_ = OperatorApp(args, root=root)
    return app_.run()


def main(argv=None):
    """``python -c "import gui; gui.main()" [gui options]``: the GUI without the CLI's
    dispatch (what the tests start as a subprocess)."""
    from bullet_therapy.cli import EXIT_USAGE, UsageError, build_parser

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "gui":
        argv.insert(0, "gui")
    try:
        args = build_parser().parse_args(argv)
    except UsageError as e:
        print(str(e), file=sys.stderr)
        return EXIT_USAGE
    return run(args)
