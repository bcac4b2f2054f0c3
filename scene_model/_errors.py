"""The error tree of ``scene_model``.

Client mistakes (``SceneModelError`` subclasses that are not ``StoreRuntimeError``) carry the
offending ``field`` and a human ``reason`` so that an HTTP layer can turn them into a 4xx answer
and an LLM can correct its call. Developer or infrastructure faults derive from
``StoreRuntimeError`` (a ``RuntimeError``). Third-party exceptions (SQLAlchemy, psycopg, sqlite3)
never leak: the store maps them at its boundary with ``raise ... from exc``.
"""

from __future__ import annotations


class SceneModelError(Exception):
    """Base of every error raised by ``scene_model``."""

    def __init__(self, reason: str, *, field: str | None = None) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


class SnapshotValidationError(SceneModelError):
    """A snapshot (or one of its fields) is invalid: schema, ranges, duplicate ids."""


class VersionConflictError(SceneModelError):
    """A publish whose version is not strictly greater than the latest stored version."""


class LineageError(SceneModelError):
    """A merge/split event that is inconsistent: unknown id, cycle, self-merge, rewritten history."""


class UnknownObjectError(SceneModelError):
    """An object id that the store has never seen (at the version asked about)."""


class UnknownVersionError(SceneModelError):
    """A version that does not exist (not yet published, or compacted away)."""


class StoreRuntimeError(SceneModelError, RuntimeError):
    """The store itself failed: database unreachable, schema mismatch, a second writer."""


class WriterConflictError(StoreRuntimeError):
    """Another writer holds the publish lock; nothing was written."""


class StoreUnavailableError(StoreRuntimeError):
    """The database could not be reached or answered with an unexpected error."""
