"""Fault injection for the store's crash and rollback tests, through SQLAlchemy's own events.

``publish`` has no hook of its own: its ``scene_version`` row is always the last statement of its
transaction (``_publish.write_version``), so a listener on ``before_cursor_execute`` that waits for
that ``INSERT`` runs with every other row of the version written and nothing committed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

from sqlalchemy import Engine, event

from ._tables import VersionRow, table_of

_VERSION_INSERT = f"INSERT INTO {table_of(VersionRow).name} "


@contextlib.contextmanager
def before_version_row(callback: Callable[[], None]) -> Iterator[None]:
    """Call ``callback`` inside every publish of this process (any store, any engine), after the
    version's other rows and before its ``scene_version`` row; an exception it raises aborts the
    publish as a database failure there would."""

    def listener(_conn: Any, _cursor: Any, statement: str, *_rest: Any) -> None:
        if statement.lstrip().upper().startswith(_VERSION_INSERT.upper()):
            callback()

    event.listen(Engine, "before_cursor_execute", listener)
    try:
        yield
    finally:
        event.remove(Engine, "before_cursor_execute", listener)
