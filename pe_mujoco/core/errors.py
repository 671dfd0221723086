"""The project's own error types: what a user did or what the machine lacks, not a bug.

Every error the package raises on purpose for a user derives from :class:`UserError`, so the CLI
prints it as one line and exits 2, while anything else (a TypeError, a KeyError...) is a bug and
keeps its traceback. Each type also derives from the builtin a caller would expect (ValueError
for a bad value, RuntimeError for something the machine cannot do), so ``except ValueError``
keeps working.
"""
from __future__ import annotations


class UserError(Exception):
    """Base of the errors a user can act on: a bad option, file or folder, or a missing facility."""


class ConfigError(UserError, ValueError):
    """A configuration value or command-line option is outside what is allowed."""


class CorruptFileError(UserError, ValueError):
    """A result, checkpoint or policy file is truncated or corrupt."""


class Unavailable(UserError, RuntimeError):
    """Something this machine lacks: a display, an OpenGL back-end, an optional package."""


class RunFailed(UserError, RuntimeError):
    """A run the command started (a subprocess, a training whose outputs are missing) did not finish."""
