"""``bullet-therapy recover PATH [--out DIR]`` (DESIGN.md section 7): the work is
`bullet_therapy.trials.journal.recover_journals`; here each session file assembled is a line on
stdout, each journal that could not be one line on stderr, and the exit status: 0 if every
journal was assembled, 2 if one was bad (or there was none), 4 if a write failed."""

from __future__ import annotations

import sys

from ..errors import EXIT_NOT_SAVED, EXIT_OK, EXIT_USAGE, NotSaved


def run(args):
    return run_recover(args.path, out=args.out)


def run_recover(path, out=None, stream=None):
    from ..trials.journal import recover_journals

    err = stream or sys.stderr
    status = EXIT_OK
    for _journal, target, error in recover_journals(path, out):
        if error is None:
            print(target)
        elif isinstance(error, NotSaved):
            print(str(error), file=err)
            status = EXIT_NOT_SAVED
        else:
            print(f"bullet-therapy recover: {error}", file=err)
            status = max(status, EXIT_USAGE)
    return status
