"""The error tree of ``eval_corpus``: a malformed scene or corpus names the file, the line and the field."""

from __future__ import annotations


class CorpusError(Exception):
    """Base of every error raised by ``eval_corpus``."""

    def __init__(
        self, reason: str, *, path: str | None = None, line: int | None = None, field: str | None = None
    ) -> None:
        self.path, self.line, self.field, self.reason = path, line, field, reason
        where = path or ""
        if line is not None:
            where += f":{line}"
        if field:
            where += f" [{field}]"
        super().__init__(f"{where}: {reason}" if where else reason)


class SceneFormatError(CorpusError):
    """A scene folder is missing a file or holds a file that does not validate."""


class CaseFormatError(CorpusError):
    """A case file (JSONL) has a line that does not validate against the case schema."""
