"""What every front end reports the same way: the error types and the exit statuses.

Exit statuses of every subcommand (DESIGN.md section 7): 0 done; 2 bad usage or bad input
found before the trial runs (one line on stderr, no traceback); 3 a headless trial ended by a
protective stop (data saved); 4 the trial ran but its file could not be written (one line
naming what failed and where the data is kept); 130 / 143 ended by SIGINT / SIGTERM (data
saved, one line naming the file); 1 internal error.
"""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_PROTECTIVE_STOP = 3
EXIT_NOT_SAVED = 4
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class BadInput(ValueError):
    """Input from outside (a file, an argument, a serial line, a task) that cannot be used.

    The message is one line that names the thing and the field, e.g.
    ``tasks/A.json: waypoints_deg[2]: PE = 170 deg is outside [-20, 160]``.
    """


class UsageError(BadInput):
    """Bad usage of the command line: reported as one line, exit status 2."""


class NotSaved(RuntimeError):
    """A trial ran but its session file could not be written. The message is one line that
    says what failed and where the data is kept (exit status 4)."""
