"""``bullet-therapy compare A.npz B.npz | DIR [--participant ID --task LABEL] [--out DIR]``
(DESIGN.md section 7): the work is `bullet_therapy.analysis.compare`; here the files it left
out are named on stderr and its summary line goes to stdout."""

from __future__ import annotations

import sys

from ..errors import EXIT_OK


def run(args):
    items = args.paths[0] if len(args.paths) == 1 else args.paths
    return run_compare(items, out=args.out, participant=args.participant, task=args.task)


def run_compare(paths_or_folder, out=None, participant=None, task=None, stream=None, stdout=None):
    """One summary line on ``stdout``, exit status 0; BadInput (exit 2 through the command
    line) for what cannot be compared."""
    from ..analysis.compare import compare_files

    notes = []
    try:
        r = compare_files(paths_or_folder, out=out, participant=participant, task=task, notes=notes)
    finally:        # the files left out are said before a refusal's line too
        for note in notes:
            print(note, file=stream or sys.stderr)
    print(r.line, file=stdout or sys.stdout)
    return EXIT_OK
