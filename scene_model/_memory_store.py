"""Operator memory in SQL: the statements behind ``remember``, ``recall`` and ``forget``.

Memory rows are independent of scene versions (an annotation names the version it was made at but
is not closed by a later publish), so each call is one short transaction of its own.
"""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import Connection, Select, delete, func, insert, select

from ._memory import MemoryKind, MemoryRecord, MemoryRecordIn
from ._tables import MemoryRow, table_of

MEM = table_of(MemoryRow).c


def insert_memory(conn: Connection, record: MemoryRecordIn, created_at: float) -> MemoryRecord:
    """Store ``record``; the stored record carries its new id."""
    rid = conn.execute(
        insert(MemoryRow)
        .values(
            session_id=record.session_id,
            kind=record.kind.value,
            text=record.text,
            object_id=record.object_id,
            point_json=None if record.point is None else json.dumps(list(record.point)),
            name=record.name,
            scene_version=record.scene_version,
            created_at=created_at,
        )
        .returning(MEM.id)
    ).scalar_one()
    return MemoryRecord(**record.model_dump(), id=int(rid), created_at=created_at)


def _like_pattern(text: str) -> str:
    """``text`` as a case-folded substring LIKE pattern (``\\`` escapes the wildcards)."""
    return "%" + text.lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"


def recall_query(session_id: str | None, object_id: int | None, text: str | None) -> Select[Any]:
    """Records in id order, filtered by session, object and a substring of the text or name."""
    q = select(
        MEM.id,
        MEM.session_id,
        MEM.kind,
        MEM.text,
        MEM.object_id,
        MEM.point_json,
        MEM.name,
        MEM.scene_version,
        MEM.created_at,
    ).order_by(MEM.id)
    if session_id is not None:
        q = q.where(MEM.session_id == session_id)
    if object_id is not None:
        q = q.where(MEM.object_id == object_id)
    if text:
        like = _like_pattern(text)
        q = q.where(
            func.lower(MEM.text).like(like, escape="\\") | func.lower(MEM.name).like(like, escape="\\")
        )
    return q


def select_memories(
    conn: Connection, session_id: str | None, object_id: int | None, text: str | None
) -> list[MemoryRecord]:
    rows: list[Any] = list(
        conn.execute(recall_query(session_id, object_id, text))
    )  # SQLAlchemy 2.0 and 2.1 stubs
    return [
        MemoryRecord(
            id=int(r[0]),
            session_id=r[1],
            kind=MemoryKind(r[2]),
            text=r[3],
            object_id=r[4],
            point=None if r[5] is None else tuple(json.loads(r[5])),
            name=r[6],
            scene_version=int(r[7]),
            created_at=float(r[8]),
        )
        for r in rows
    ]


def delete_memory(conn: Connection, memory_id: int) -> bool:
    """Whether a record with that id existed (and is now gone)."""
    return bool(conn.execute(delete(MemoryRow).where(MEM.id == memory_id)).rowcount)
