"""The error tree of ``sandbox``."""

from __future__ import annotations


class SandboxError(Exception):
    """Base of every error raised by ``sandbox``."""

    def __init__(self, reason: str, *, field: str | None = None) -> None:
        self.reason, self.field = reason, field
        super().__init__(f"{field}: {reason}" if field else reason)


class BenchInputError(SandboxError):
    """A corpus, a scene folder or a report given to the CLI is missing or malformed."""


class SandboxRuntimeError(SandboxError, RuntimeError):
    """The sandbox itself failed (store, worker); not a scoring outcome."""
