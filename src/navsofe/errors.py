"""Errors that reach the user as a one-line message and exit status 2 (never a traceback)."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in something the user supplied: a file, a key, a value, an option.

    The message must say where (file, key or line) and what was expected. The command line
    prints ``navsofe: error: <message>`` and exits with status 2.
    """


class ScenarioError(UserError):
    """An invalid scenario or profile file."""


class DataFormatError(UserError):
    """A malformed or truncated data file (RINEX, SP3, UBX, IMU log, ...)."""


class DataWarning(UserWarning):
    """Something in a data file was dropped or read as missing (the message says what and how
    many); the command line prints it as one line, ``navsofe: warning: <message>``."""
