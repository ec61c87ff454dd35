"""Trials cut short (a crash, a kill) leave journals in the output folder: when the operator's
window opens, it offers to assemble them into session files (`bullet_therapy.trials.journal`,
as ``bullet-therapy recover`` does). With --autostart there is no dialog: one line says what to
run, and nothing is changed.
"""

from __future__ import annotations

from pathlib import Path
from tkinter import messagebox

__all__ = ["offer_recovery"]


def offer_recovery(app):
    """Look for journals under the command line's output folder of ``app`` (the `OperatorApp`)
    and offer to recover them; returns the names of the session files recovered."""
    from ..trials.journal import SUFFIX, recover

    out = Path(app.args.out)
    journals = sorted(out.glob(f"*{SUFFIX}")) + sorted(out.glob(f"sub-*/*{SUFFIX}")) if out.is_dir() else []
    if not journals:
        return []
    names = ", ".join(j.name for j in journals[:3]) + (" ..." if len(journals) > 3 else "")
    if app.autostart:     # no dialogs: say what to do, change nothing
        app.say(f"bullet-therapy: {len(journals)} trial(s) cut short in {out} ({names}): "
                f"bullet-therapy recover {out} assembles them", "stderr")
        return []
    if not messagebox.askyesno(
            "Unfinished trials", f"{len(journals)} trial(s) in {out} were cut short (a crash "
            f"or a kill) and not saved:\n{names}\n\nAssemble them into session files now?",
            parent=app.root):
        return []
    done = []
    for j in journals:
        try:
            done.append(recover(j).name)
        except Exception as e:   # noqa: BLE001 - one bad journal must not stop the others
            app.report(f"{j.name}: {e}")
    if done:
        app.set_status(f"recovered: {', '.join(done)}")
    return done
