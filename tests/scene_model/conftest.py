"""Store-test fixtures: raw row counts straight from the database (not through the store)."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from sqlalchemy import create_engine, text

TABLES = ("scene_version", "object_identity", "object_state", "merge_event", "split_event", "memory_record")

RowCounts = Callable[[str], dict[str, int]]


def _row_counts(url: str) -> dict[str, int]:
    eng = create_engine(url)
    try:
        with eng.connect() as conn:
            return {t: int(conn.execute(text(f"SELECT count(*) FROM {t}")).scalar_one()) for t in TABLES}
    finally:
        eng.dispose()


@pytest.fixture
def row_counts() -> RowCounts:
    """``row_counts(url)``: rows per store table, read with a separate engine."""
    return _row_counts
