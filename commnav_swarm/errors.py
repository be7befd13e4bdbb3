"""The errors a user can fix, with the exit code the CLI gives each: one line, never a traceback.

Library functions raise these (a notebook user sees the same message as a CLI user); ``commnav`` prints
``commnav: error: <message>`` and exits with :attr:`CommnavError.exit_code`.
"""

from __future__ import annotations


class CommnavError(Exception):
    """A failure the user can act on; the message names what was wrong (an option, a file, a field)."""

    exit_code = 1


class UsageError(CommnavError, ValueError):
    """A wrong argument: a bad option value, an unusable path, a malformed scenario (exit code 2)."""

    exit_code = 2


class DataError(CommnavError):
    """An input file that cannot be used for what was asked (not a recording, nothing to recover) (exit code 1)."""

    exit_code = 1
