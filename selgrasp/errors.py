"""The command line's errors: what a user did wrong (exit 2) apart from what failed during the work (exit 1)."""

from __future__ import annotations


class UsageError(ValueError):
    """A bad argument, input file, setting, folder or missing extra, found before any work: ``selgrasp: error:
    <what>: <why>`` and exit code 2 (a ``ValueError`` to library callers)."""


class CommandError(SystemExit):
    """How ``selgrasp.cli.main`` ends a failed command once it has printed the error: the exit code (2 usage,
    1 runtime) for the interpreter, the message as its text (``str``) for a caller that catches it."""

    def __init__(self, message: str, code: int):
        super().__init__(code)
        self.message = message

    def __str__(self) -> str:
        return self.message
