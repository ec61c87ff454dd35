"""``bullet-therapy replay FILE.npz [--speed X] [--close-at-end] [--strain-map FILE]``
(DESIGN.md section 7): the file and the strain map are checked before any window opens (one
line, exit 2), and a machine without a display is told so; the window is
`bullet_therapy.gui.replay_window`."""

from __future__ import annotations

import os
import sys

from ..errors import UsageError
from .trial_options import strain_map_checked


def run(args):
    from ..storage.session_file import read_session

    read_session(args.file)               # a bad file is one line, before any window opens
    strain_map_checked(args.strain_map)
    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        raise UsageError("bullet-therapy replay: needs a display (DISPLAY is not set); "
                         "`bullet-therapy analyze` makes figures without one")
    from ..gui import replay_window

    return replay_window.run(args.file, speed=args.speed, close_at_end=args.close_at_end,
                             strain_map=args.strain_map)
