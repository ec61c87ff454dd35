"""Compare with the last session (issue 15): the set-up column's button and the figure's window.

The comparison is `bullet_therapy.analysis.compare`'s (which cells rose or fell beyond the
noise between the participant's last two sessions of the task); this panel finds the two
files from the set-up, shows the summary line in the status bar and the figure in a window.
"""

from __future__ import annotations

import tkinter as tk
from tkinter import ttk

from ..errors import BadInput

__all__ = ["ComparePanel"]


class ComparePanel:
    """The compare button, in the set-up column (``setup``, a `SetupPanel`) at its next row."""

    def __init__(self, app, setup):
        self.app, self.setup = app, setup
        self.button = ttk.Button(setup.frame, text="Compare with the last session", command=self.compare_last)
        setup.add_row(self.button, sticky="we", pady=(2, 2))
        self.result = None        # the last `CompareResult`
        self.window = None        # the figure's window
        self.photo = None

    def who(self):
        """(output folder, participant, task label) of the set-up, for `compare_last`."""
        s = self.setup
        task = s.var_task.get()
        if task == "file":
            # a task file's label is its sanitised name: taken from the last saved trial's file
            # name (cheap; loading the file here would check its path on every refresh)
            from ..storage.session_file import parse_session_name
            saved = self.app.saved_path
            parsed = parse_session_name(saved) if saved else None
            task = parsed[1] if parsed else None
        return (*s.who(), task)

    def candidates(self):
        folder, participant, task = self.who()
        if task is None:
            return []
        from ..analysis.compare import sessions_of
        return sessions_of(folder, participant, task)

    def refresh(self, trial):
        self.button.configure(state="normal" if not trial and len(self.candidates()) >= 2 else "disabled")

    def compare_last(self):
        """Compare the last two saved sessions of the set-up's participant and task: the
        summary line in the status bar, the figure in a window. Returns the result, or None."""
        from ..analysis.compare import compare_files, last_two

        folder, participant, task = self.who()
        notes = []          # files passed over, said on the terminal also when compare refuses
        try:
            result = compare_files(last_two(folder, participant, task or "?"), notes=notes)
        except BadInput as e:
            for line in notes:
                self.app.say(line, "stderr")
            self.app.set_status(f"compare: {e}")
            self.result = None
            return None
        for line in notes:
            self.app.say(line, "stderr")
        self.result = result
        self.app.set_status(result.line)
        png = next((p for p in result.files if p.suffix == ".png"), None)
        if png is not None:
            win = tk.Toplevel(self.app.root)
            win.title(f"bullet_therapy - compare: {result.line.split(':')[0]}")
            photo = tk.PhotoImage(master=win, file=str(png))
            if photo.width() > 1400:      # the 150 dpi figure: halve it to fit a laptop screen
                photo = photo.subsample(2, 2)
            self.photo = photo            # Tk shows an image only while Python holds it
            ttk.Label(win, image=photo).pack()
            ttk.Label(win, text=result.line, style="Sub.TLabel", wraplength=photo.width()).pack(
                anchor="w", padx=6, pady=4)
            win.bind("<Escape>", lambda e: win.destroy())
            self.window = win
        return result
