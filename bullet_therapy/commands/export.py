"""``bullet-therapy export PATH --csv | --bids DIR | --opensim | --strain-layout`` (DESIGN.md
section 7): the writers are in `bullet_therapy.storage` (`csv_export`, `bids_export`,
`opensim`, `strain_map`) and return what they wrote; here each says it in one line on stdout."""

from __future__ import annotations

import sys

from ..errors import EXIT_OK


def run(args):
    if args.bids is not None:
        return export_bids(args.file, args.bids)
    if getattr(args, "opensim", False):
        return export_opensim(args.file)
    if getattr(args, "strain_layout", False):
        return export_strain_layout(args.file)
    return export_csv(args.file)


def export_csv(file, stream=None):
    """``--csv``: ``<stem>.csv`` beside the session file; returns the exit status (0). A broken
    file raises SessionFileError (one line, exit 2)."""
    from ..storage.csv_export import CSV_COLUMNS
    from ..storage.csv_export import export_csv as write

    target = write(file)
    with open(target, encoding="utf-8") as f:
        rows = sum(1 for _ in f) - 1
    print(f"{target}  {rows} samples x {len(CSV_COLUMNS)} columns", file=stream or sys.stdout)
    return EXIT_OK


def export_bids(path, out, stream=None):
    """``--bids DIR``: the session file, or a study folder's sessions, as a BIDS dataset."""
    from ..storage.bids_export import export_bids as write

    skipped = []
    done = write(path, out, skipped)
    left = f" ({len(skipped)} cop{'y' if len(skipped) == 1 else 'ies'} made by analyze left out)" if skipped else ""
    print(f"{out}  BIDS dataset of {len(done)} session(s){left}", file=stream or sys.stdout)
    return EXIT_OK


def export_opensim(file, stream=None):
    """``--opensim``: ``<stem>.mot`` beside the session file."""
    from ..storage.opensim import export_opensim as write

    print(write(file), file=stream or sys.stdout)
    return EXIT_OK


def export_strain_layout(file, stream=None):
    """``--strain-layout``: ``<stem>_strain_layout.npy`` beside the session file."""
    from ..storage.strain_map import THEIR_SHAPE
    from ..storage.strain_map import export_strain_layout as write

    target = write(file)
    print(f"{target}  {THEIR_SHAPE[0]} x {THEIR_SHAPE[1]} x {THEIR_SHAPE[2]} [AR][PE][SE], "
          "NaN where our grid has no node", file=stream or sys.stdout)
    return EXIT_OK
