"""Running the real command line from a test, and checking a refusal (one line, exit 2)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cli(*argv, env=None, timeout=120):
    """``bullet-therapy ARGV`` from this checkout, as a user runs it (a subprocess)."""
    return subprocess.run([sys.executable, str(ROOT / "run_app.py"), *argv], capture_output=True,
                          text=True, timeout=timeout, env=env)


def one_line_exit_2(r, *words):
    """Exit status 2, one line on stderr, no traceback, the line naming ``words``; returns it."""
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-500:]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]
