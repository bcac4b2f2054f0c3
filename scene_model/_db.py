"""Database plumbing of the store: engines per backend and the mapping of driver errors."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError, IntegrityError, OperationalError, SQLAlchemyError

from ._errors import SceneModelError, StoreRuntimeError, StoreUnavailableError, WriterConflictError


@contextlib.contextmanager
def mapped_db_errors(what: str) -> Iterator[None]:
    """Turn SQLAlchemy/DBAPI exceptions into the store's error tree."""
    try:
        yield
    except SceneModelError:
        raise
    except OperationalError as exc:
        msg = str(exc.orig) if exc.orig is not None else str(exc)
        low = msg.lower()
        if "locked" in low or "busy" in low or "lock timeout" in low or "lock_timeout" in low:
            raise WriterConflictError(f"{what}: another writer holds the lock ({msg})") from exc
        raise StoreUnavailableError(f"{what}: {msg}") from exc
    except IntegrityError as exc:
        raise StoreRuntimeError(f"{what}: integrity violation {exc.orig}") from exc
    except DBAPIError as exc:
        sqlstate = getattr(exc.orig, "sqlstate", None)
        if sqlstate in ("55P03", "40001", "40P01"):
            raise WriterConflictError(f"{what}: another writer holds the lock ({exc.orig})") from exc
        raise StoreUnavailableError(f"{what}: {exc.orig}") from exc
    except SQLAlchemyError as exc:
        raise StoreUnavailableError(f"{what}: {exc}") from exc


def store_backend(url: str) -> tuple[str, bool]:
    """(backend, in memory) of a store URL; ``StoreUnavailableError`` (field ``url``) for a malformed
    URL or a backend other than SQLite and PostgreSQL (``SceneStore`` and ``AgentStateStore``)."""
    try:
        parsed = make_url(url)
    except Exception as exc:  # sqlalchemy raises ArgumentError for malformed URLs
        raise StoreUnavailableError(f"not a database URL: {url!r}", field="url") from exc
    backend = parsed.get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise StoreUnavailableError(
            f"unsupported backend {backend!r}: use sqlite:///FILE.db or postgresql+psycopg://...", field="url"
        )
    return backend, backend == "sqlite" and parsed.database in (None, "", ":memory:")


def make_engines(
    url: str, backend: str, writer_timeout_s: float, echo: bool = False
) -> tuple[Engine, Engine, Engine]:
    """(reader, writer, fast): snapshot-isolated reads, locked writes, and single statements
    in autocommit (the cache-hit path of ``latest``/``resolve``: one round trip)."""
    if backend == "sqlite":
        busy_ms = int(writer_timeout_s * 1000)

        def sqlite_engine(begin: str | None) -> Engine:
            eng = create_engine(url, echo=echo, connect_args={"check_same_thread": False, "timeout": 0})

            @event.listens_for(eng, "connect")
            def _on_connect(dbapi_conn: Any, _rec: Any) -> None:
                dbapi_conn.isolation_level = None  # transactions are begun below
                cur = dbapi_conn.cursor()
                # busy_timeout first: switching a new file to WAL takes an exclusive lock, and
                # without the timeout a second opener of a file being created failed at once
                cur.execute(f"PRAGMA busy_timeout={busy_ms}")
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA foreign_keys=ON")
                cur.execute("PRAGMA synchronous=NORMAL")
                cur.close()

            if begin is not None:

                @event.listens_for(eng, "begin")
                def _on_begin(conn: Connection) -> None:
                    conn.exec_driver_sql(begin)

            return eng

        return sqlite_engine("BEGIN"), sqlite_engine("BEGIN IMMEDIATE"), sqlite_engine(None)
    # no pool_pre_ping: it costs a round trip per checkout; a dropped connection surfaces as
    # StoreUnavailableError once and the pool replaces it
    connect_args = {"connect_timeout": 5}
    reader = create_engine(url, echo=echo, isolation_level="REPEATABLE READ", connect_args=connect_args)
    writer = create_engine(url, echo=echo, connect_args=connect_args)
    fast = create_engine(url, echo=echo, isolation_level="AUTOCOMMIT", connect_args=connect_args)
    return reader, writer, fast
