"""Retention: dropping old versions (``compact``) and measuring what the database occupies.

Compaction keeps the newest ``keep_last`` versions readable: it deletes the object rows that ended
at or before the oldest kept version and the version rows older than it. Identities, lineage,
memory and artefacts stay.
"""

from __future__ import annotations

from sqlalchemy import Connection, Engine, delete, select, text

from ._errors import SnapshotValidationError
from ._tables import ObjectStateRow, VersionRow, table_of

OS = table_of(ObjectStateRow).c
V = table_of(VersionRow).c

_Q_PG_BYTES = text(
    "SELECT coalesce(sum(pg_total_relation_size(c.oid)), 0) FROM pg_class c "
    "JOIN pg_namespace n ON n.oid = c.relnamespace "
    "WHERE n.nspname = current_schema() AND c.relkind = 'r'"
)


def check_keep_last(keep_last: int) -> None:
    if keep_last < 1:
        raise SnapshotValidationError(f"keep_last must be >= 1, got {keep_last}", field="keep_last")


def compact_scene(conn: Connection, scene_id: str, keep_last: int) -> int:
    """Rows deleted (object rows + version rows); 0 when fewer than ``keep_last`` versions exist."""
    vs = [
        int(r[0])
        for r in conn.execute(
            select(V.version).where(V.scene_id == scene_id).order_by(V.version.desc()).limit(keep_last)
        )
    ]
    if len(vs) < keep_last:
        return 0
    oldest = vs[-1]
    n_obj = conn.execute(
        delete(ObjectStateRow).where(OS.scene_id == scene_id, OS.valid_to <= oldest)
    ).rowcount
    n_ver = conn.execute(delete(VersionRow).where(V.scene_id == scene_id, V.version < oldest)).rowcount
    return int(n_obj) + int(n_ver)


def sqlite_bytes(writer: Engine) -> int:
    """File pages after a WAL checkpoint (on an autocommit DBAPI connection: a checkpoint needs no
    transaction)."""
    raw = writer.raw_connection()
    try:
        cur = raw.cursor()
        cur.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        pages = cur.execute("PRAGMA page_count").fetchone()[0]
        size = cur.execute("PRAGMA page_size").fetchone()[0]
        cur.close()
    finally:
        raw.close()
    return int(pages) * int(size)


def postgres_bytes(conn: Connection) -> int:
    """Total relation size of the tables in the current schema."""
    return int(conn.execute(_Q_PG_BYTES).scalar() or 0)
