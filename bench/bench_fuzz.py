"""The long fuzz pass of every door (the test suite runs a short one).

    python bench/bench_fuzz.py [--cases 10000] [--seed 0]

Serial lines, task definitions and session files go through their real readers in-process
(``--cases`` each; session files a tenth of it); argument lists and corrupted files go through
the real command line, one subprocess per case with a 60 s time and a 3 GB memory limit
(a twentieth of ``--cases`` each: a case costs about a second). Prints, per door, what was
accepted, refused and crashed (a traceback, exit 1, a signal, a hang or a memory blow-up),
the peak memory of any case and the slowest case. Exit status 1 if anything crashed.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tools.fuzz import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
