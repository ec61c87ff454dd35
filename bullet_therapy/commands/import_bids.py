"""``bullet-therapy import-bids DIR --out D`` (DESIGN.md section 7): the work is
`bullet_therapy.storage.bids_import.import_bids`; here the progress bar (a big table, on
stderr) and the summary line."""

from __future__ import annotations

import sys

from ..errors import EXIT_OK
from .progress import ProgressBar


def run(args):
    return run_import_bids(args.dir, args.out)


def run_import_bids(directory, out, stream=None):
    """Rebuild the session files of the dataset ``directory`` under ``out``; returns the exit
    status (0). Refusals raise (`storage.bids_layout.BidsError`, `SessionFileError`: exit 2)."""
    from ..storage.bids_import import import_bids

    done = import_bids(directory, out, progress=ProgressBar)
    print(f"{out}  {len(done)} session file(s) rebuilt from {directory}", file=stream or sys.stdout)
    return EXIT_OK
