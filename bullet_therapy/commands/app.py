"""The headless front end: one `TrialSpec` -> `Trial` -> a saved file and one summary line.

``bullet-therapy trial --headless`` runs a trial through the one lifecycle
(`bullet_therapy.trials.trial.Trial`), with a progress bar on stderr and one line on stdout. Ctrl+C
and SIGTERM end it the way the operator's End trial does: saved, one line naming the file,
exit 130 / 143. Without a display, ``bullet-therapy gui`` runs this instead (a demo trial).
"""

from __future__ import annotations

import os
import sys

from ..errors import EXIT_NOT_SAVED, EXIT_OK, EXIT_PROTECTIVE_STOP, NotSaved, UsageError
from .progress import ProgressBar
from ..trials.signals import SIGNAL_EXIT, interrupts_end, signal_exit_status
from ..trials.summary import summary_line
from ..trials.trial import Trial

__all__ = ["run_trial", "run_gui", "report_saved"]


def run_trial(spec):
    """Run one headless trial for ``spec``; returns the exit status (DESIGN.md section 7)."""
    trial = Trial.open(spec, notify=_say)
    try:
        with interrupts_end(trial.request_stop):
            trial.begin()
            bar = ProgressBar(f"task {trial.loop.task.label}", 100.0, " %")
            trial.run(lambda fraction: bar.update(100.0 * fraction))
            bar.close()
        try:
            saved = trial.save()
        except NotSaved as e:
            print(str(e), file=sys.stderr)
            return EXIT_NOT_SAVED
    finally:
        trial.close()
    report_saved(saved)
    if saved.interrupted in SIGNAL_EXIT:
        print(f"bullet-therapy: {saved.interrupted}: the trial ended early and was saved in {saved.path}",
              file=sys.stderr)
        return signal_exit_status(saved.interrupted)
    if saved.stopped:
        print(f"bullet-therapy: protective stop: {saved.stop_reason} (data saved in {saved.path})",
              file=sys.stderr)
        return EXIT_PROTECTIVE_STOP
    return EXIT_OK


def report_saved(saved):
    """A saved trial's summary line on stdout (`trials.summary.summary_line`), and on stderr
    the note when its run moved: for the headless trial and, per trial, the GUI."""
    print(summary_line(saved), flush=True)
    if saved.note:
        print(f"bullet-therapy: {saved.note}", file=sys.stderr)


def _say(line):
    print(line, file=sys.stderr)


def run_gui(spec, autostart=False):
    """The operator's and participant's windows; with no display, a headless demo trial."""
    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        _no_window_for(spec.input, "DISPLAY is not set")
        print("bullet-therapy: no display (DISPLAY is not set): running a headless demo trial "
              "instead", file=sys.stderr)
        return run_trial(spec)
    from .. import gui

    def say(text, stream):       # the window's lines for the terminal, as they happen
        print(text, file=sys.stderr if stream == "stderr" else sys.stdout, flush=True)

    try:
        return gui.run(spec, autostart=autostart, say=say)
    except gui.NoDisplay as e:
        _no_window_for(spec.input, str(e))
        print(f"bullet-therapy: cannot open a window ({e}): running a headless demo trial instead",
              file=sys.stderr)
        return run_trial(spec)


def _no_window_for(source, why):
    """The keyboard and the slider are the window's: without one there is no demo to run."""
    if source in ("keyboard", "slider"):
        raise UsageError(f"bullet-therapy gui: --input {source} needs the operator's window, and none "
                         f"can open ({why}); start it where there is a display, or use --input sim "
                         "or serial:PORT for a headless trial")
