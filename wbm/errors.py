"""`WbmError`: the base of every error that a user's input or environment causes.

Each room keeps its own error type (`DemoFormatError`, `CheckpointError`, ...)
and derives it from `WbmError` as well as from the builtin it always was
(`ValueError`, `RuntimeError`), so `except ValueError` keeps working. The `wbm`
command prints a `WbmError` as one line, `wbm <command>: <message>`, with exit
status 2 (`wbm.cli`); anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class WbmError(Exception):
    """An error the user can act on: the message names the file, the field and what was expected."""


class UsageError(WbmError, ValueError):
    """A command's options do not fit together (or name something that is not there)."""
