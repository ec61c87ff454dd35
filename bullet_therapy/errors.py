"""The one error type the command line reports as bad input (exit status 2, one line)."""


class BadInput(ValueError):
    """Input from outside (a file, an argument, a serial line, a task) that cannot be used.

    The message is one line that names the thing and the field, e.g.
    ``tasks/A.json: waypoints_deg[2]: PE = 170 deg is outside [-20, 160]``.
    """
