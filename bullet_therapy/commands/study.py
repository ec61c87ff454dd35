"""``bullet-therapy study``: run (or resume) a simulated study (`bullet_therapy.study.run`),
with a progress bar and notes on stderr, one summary line on stdout, and the exit status."""

from __future__ import annotations

import sys

from ..errors import EXIT_INTERNAL, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM
from .progress import ProgressBar

__all__ = ["study_command"]


class _Bar:
    """The study's `ProgressBar`, made at the first report (when the plan's size is known)."""

    def __init__(self, stream):
        self.stream, self.bar = stream, None

    def __call__(self, done, total):
        if self.bar is None:
            self.bar = ProgressBar("study", total, " trials", stream=self.stream, each_item=True)
        self.bar.update(done)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def study_command(spec, stream=None):
    """Run the `StudySpec` ``spec``; returns the exit status. Bad usage raises (the CLI's
    one line, exit 2); progress and notes go to ``stream`` (stderr)."""
    from ..study.run import run_study

    err = stream or sys.stderr
    bar = _Bar(err)
    try:
        r = run_study(spec, progress=bar, note=lambda line: print(line, file=err))
    finally:
        bar.close()
    if r.errors:
        for f in r.errors:
            print(f"study: {f['file']}: internal error:\n{f['traceback']}", file=err, end="")
        print("bullet-therapy: internal error (a bug: please report it with the lines above)", file=err)
        return EXIT_INTERNAL
    note = f", {r.failed_twins} calibrated twin(s) whose calibration was refused" if r.failed_twins else ""
    note += f", {r.occupied} planned name(s) held by another trial" if r.occupied else ""
    print(f"{r.out}: {r.planned} trials of {r.who} ({len(r.ran)} run, {r.kept} kept{note}) in {r.wall_s:.1f} s; "
          f"manifest {r.manifest}")
    if r.stopped:
        left = r.pending - len(r.ran)
        cut = f" ({', '.join(str(r.out / f) for f in r.interrupted)}: run again on resume)" if r.interrupted else ""
        print(f"study: {r.stopped}: stopped handing out trials; {len(r.ran)} saved this run, {len(r.interrupted)} "
              f"of them cut short{cut}, {left} not run; the same command resumes", file=err)
        return EXIT_SIGINT if r.stopped == "SIGINT" else EXIT_SIGTERM
    return EXIT_OK
