"""The errors a user can fix, with the exit code the CLI gives each: one line, never a traceback.

The exceptions of a swarm run that carry what it recorded (``RunFailed``, ``RunInterrupted``) are beside that run,
in :mod:`commnav_swarm.run`: this module imports nothing of the package, so every layer can raise its errors.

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


class WriteFailed(CommnavError):
    """An output file could not be written: its disk is full, over quota, or refused the write (exit code 1). The
    message names the file and the disk; what was written before (other files, a recording's earlier chunks) is
    kept. Built by :func:`commnav_swarm.paths.write_failed` from the OSError."""

    exit_code = 1


class MissingExtra(CommnavError):
    """An optional package a function needs is not installed; the message names the extra to install (exit 2)."""

    exit_code = 2
