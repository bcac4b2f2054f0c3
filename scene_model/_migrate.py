"""Schema creation and in-place migration of the store layout (see ``_tables.py`` for versions)."""

from __future__ import annotations

from sqlalchemy import Connection, insert, inspect, select, text, update
from sqlmodel import SQLModel

from ._codec import decode_object, object_json, state_hash
from ._errors import StoreRuntimeError
from ._tables import (
    AGENT_TABLES_V5,
    EVENT_TABLE,
    STORE_SCHEMA_VERSION,
    TABLES,
    ArtifactRow,
    ObjectIdentityRow,
    SchemaMetaRow,
    table_of,
)

_KEY = "store_schema_version"
_M = table_of(SchemaMetaRow).c


def stored_schema_version(conn: Connection) -> int | None:
    if "schema_meta" not in inspect(conn).get_table_names():
        return None
    v = conn.execute(select(_M.value).where(_M.key == _KEY)).scalar()
    if v is None:
        raise StoreRuntimeError("schema_meta has no store_schema_version row", field="schema_meta")
    return int(v)


def ensure_schema(conn: Connection, backend: str) -> int:
    """Create the layout in an empty database or migrate an older one; return the version found."""
    tables = set(inspect(conn).get_table_names())
    found = stored_schema_version(conn)
    if found is None:
        ours = {t.name for t in TABLES}
        if tables & ours:
            raise StoreRuntimeError(
                f"the database has store tables {sorted(tables & ours)} but no schema_meta; "
                "refusing to guess its layout",
                field="schema_meta",
            )
        SQLModel.metadata.create_all(conn, tables=TABLES)
        conn.execute(insert(SchemaMetaRow).values(key=_KEY, value=str(STORE_SCHEMA_VERSION)))
        return STORE_SCHEMA_VERSION
    if found > STORE_SCHEMA_VERSION:
        raise StoreRuntimeError(
            f"database layout {found} is newer than this code's layout {STORE_SCHEMA_VERSION}; "
            "upgrade cognitivereality",
            field="schema_meta",
        )
    if found < 1:
        raise StoreRuntimeError(f"unknown database layout {found}", field="schema_meta")
    v = found
    if v == 1:
        _migrate_1_to_2(conn, backend)
        v = 2
    if v == 2:
        conn.execute(text("CREATE INDEX ix_object_state_from ON object_state (scene_id, valid_from)"))
        v = 3
    if v == 3:
        table_of(ArtifactRow).create(conn)
        v = 4
    if v == 4:
        SQLModel.metadata.create_all(conn, tables=AGENT_TABLES_V5)
        v = 5
    if v == 5:
        EVENT_TABLE.create(conn)
        v = 6
    if v != found:
        conn.execute(update(SchemaMetaRow).where(_M.key == _KEY).values(value=str(v)))
    return found


def _migrate_1_to_2(conn: Connection, backend: str) -> None:
    """Add ``object_identity`` (backfilled from states and lineage) and ``object_state.state_hash``."""
    SQLModel.metadata.create_all(conn, tables=[table_of(ObjectIdentityRow)])
    conn.execute(
        text(
            "INSERT INTO object_identity (scene_id, object_id, first_version) "
            "SELECT scene_id, object_id, min(v) FROM ("
            " SELECT scene_id, object_id, valid_from AS v FROM object_state"
            " UNION ALL SELECT scene_id, absorbed_id, version FROM merge_event"
            " UNION ALL SELECT scene_id, survivor_id, version FROM merge_event"
            " UNION ALL SELECT scene_id, source_id, version FROM split_event"
            ") ids GROUP BY scene_id, object_id"
        )
    )
    conn.execute(text("ALTER TABLE object_state ADD COLUMN state_hash VARCHAR(32) NOT NULL DEFAULT ''"))
    rows = list(conn.execute(text("SELECT id, state_json FROM object_state")))
    for rid, js in rows:
        h = state_hash(object_json(decode_object(js)))
        conn.execute(text("UPDATE object_state SET state_hash = :h WHERE id = :i"), {"h": h, "i": rid})
    del backend
