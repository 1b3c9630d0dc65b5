"""The one exception type the core raises for problems a user can fix.

The CLI prints it as ``error: FILE: reason`` and the Blender layer shows it as a
report; anything else escaping the core is a bug.
"""


class RomoError(Exception):
    """A user-facing problem: bad file, bad parameter, missing model."""

    def __init__(self, message, path=None):
        super().__init__(message)
        self.path = None if path is None else str(path)

    def __str__(self):
        msg = super().__str__()
        return f"{self.path}: {msg}" if self.path else msg


def stdout_to_stderr():
    """Context manager: file descriptor 1 goes to stderr meanwhile, so Blender's own
    report lines ("Info: ...", written by C code) cannot mix with a command's JSON output."""
    import contextlib
    import os
    import sys

    @contextlib.contextmanager
    def redirect():
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            os.dup2(2, 1)
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)

    return redirect()
