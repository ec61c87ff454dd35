"""The headless front end: one `TrialSpec` -> `Trial` -> a saved file and one summary line.

``bullet-therapy trial --headless`` runs a trial through the one lifecycle
(`bullet_therapy.trials.trial.Trial`), with a progress bar on stderr and one line on stdout. Ctrl+C
and SIGTERM end it the way the operator's End trial does: saved, one line naming the file,
exit 130 / 143. Without a display, ``bullet-therapy gui`` runs this instead (a demo trial).
"""

from __future__ import annotations

import os
import sys

from ..errors import (EXIT_NOT_SAVED, EXIT_OK, EXIT_PROTECTIVE_STOP, EXIT_SIGINT, EXIT_SIGTERM,
                     NotSaved, UsageError)
from .progress import ProgressBar
from ..trials.trial import Trial, interrupts_end

__all__ = ["run_trial", "run_gui"]

_SIGNAL_EXIT = {"SIGINT": EXIT_SIGINT, "SIGTERM": EXIT_SIGTERM}


def run_trial(spec):
    """Run one headless trial for ``spec``; returns the exit status (DESIGN.md section 7)."""
    trial = Trial.open(spec)
    asked = []
    try:
        with interrupts_end(asked.append):
            trial.begin()
            bar = ProgressBar(f"task {trial.loop.task.label}", 100.0, " %")

            def progress(fraction):
                if asked and trial.interrupted is None:
                    trial.interrupt(asked[0])
                bar.update(100.0 * fraction)

            if asked:
                trial.interrupt(asked[0])
            trial.run(progress)
            bar.close()
        try:
            saved = trial.save()
        except NotSaved as e:
            print(str(e), file=sys.stderr)
            return EXIT_NOT_SAVED
    finally:
        trial.close()
    loop, arrays, path = trial.loop, saved.arrays, saved.path
    sim_s = float(arrays["t"][-1]) if len(arrays["t"]) else 0.0
    ending = ""
    if loop.stopped:
        ending = "  PROTECTIVE STOP"
    elif trial.interrupted:
        ending = f"  interrupted: {trial.interrupted}"
    elif loop.ended:
        ending = f"  ended: {loop.ended}"
    recovery = saved.metadata.get("recovery")
    if recovery:
        # a simulated patient does not follow the task's reference: the figure of merit is
        # how close the map comes to what they felt
        def num(v):
            return "-" if v is None else f"{v:.3f}"
        scores = (f"recovery_error {num(recovery['error'])}  recovery_floor {num(recovery['floor'])}  "
                  f"patient {saved.metadata['patient']['name']}")
    else:
        scores = (f"intensity_score {float(arrays['intensity_score']):.3f}  map_score "
                  f"{float(arrays['map_score']):.3f}  map_score_layer {float(arrays['map_score_layer']):.3f}")
    print(f"{path}  duration {sim_s:.1f} s  {scores}  "
          f"real-time factor {sim_s / max(trial.wall_s, 1e-9):.1f}x{ending}")
    if saved.note:
        print(f"bullet-therapy: {saved.note}", file=sys.stderr)
    if trial.interrupted in _SIGNAL_EXIT:
        print(f"bullet-therapy: {trial.interrupted}: the trial ended early and was saved in {path}",
              file=sys.stderr)
        return _SIGNAL_EXIT[trial.interrupted]
    if loop.stopped:
        reason = next((e["detail"] for e in loop.events if e["kind"] == "protective_stop"), "")
        print(f"bullet-therapy: protective stop: {reason} (data saved in {path})", file=sys.stderr)
        return EXIT_PROTECTIVE_STOP
    return EXIT_OK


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
