"""Helpers shared by the Tk tests: clicking a button with real events, screenshots."""

import shutil
import subprocess

from conftest import SHOTS


def press_button(app, button):
    """Click a ttk button with generated pointer events (Enter, press, release)."""
    app.pump(0.05)
    w, h = button.winfo_width(), button.winfo_height()
    button.event_generate("<Enter>", x=w // 2, y=h // 2)
    button.event_generate("<ButtonPress-1>", x=w // 2, y=h // 2)
    button.event_generate("<ButtonRelease-1>", x=w // 2, y=h // 2)
    app.pump(0.05)


def shot(app, name):
    """Screenshots of both windows (each raised first) into screenshots/NAME_*.png."""
    if shutil.which("import") is None:
        return
    for suffix, win in (("operator", app.root), ("participant", app.participant)):
        win.lift()
        app.pump(0.3)
        subprocess.run(["import", "-window", win.wm_frame(), str(SHOTS / f"{name}_{suffix}.png")],
                       check=False, timeout=20, capture_output=True)
