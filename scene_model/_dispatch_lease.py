"""``DispatchLease``: which process sends a robot's outbox (see ``_agent_store.py``)."""

from __future__ import annotations

import contextlib
import threading

from sqlalchemy import Connection, Engine, text

from ._db import mapped_db_errors


class DispatchLease:
    """Who dispatches ``robot_id``'s outbox: PostgreSQL session advisory lock on a held connection
    (released by the server when the holder's connection dies); on SQLite always held."""

    def __init__(self, engine: Engine, backend: str, robot_id: str) -> None:
        self._engine = engine
        self._backend = backend
        self.robot_id = robot_id
        self._conn: Connection | None = None
        self._lock = threading.Lock()

    @property
    def held(self) -> bool:
        return self._backend == "sqlite" or self._conn is not None

    def try_acquire(self) -> bool:
        """True when this process holds the lease (acquiring it if free)."""
        if self._backend == "sqlite":
            return True
        with self._lock:
            if self._conn is not None:
                return True
            with mapped_db_errors("dispatch lease"):
                conn = self._engine.connect()
                try:
                    got = conn.execute(
                        text(
                            "SELECT pg_try_advisory_lock(hashtext(current_schema() || ':cogreal:dispatch:' || :r))"
                        ),
                        {"r": self.robot_id},
                    ).scalar()
                    conn.commit()
                except Exception:
                    conn.close()
                    raise
            if not got:
                conn.close()
                return False
            self._conn = conn
            return True

    def release(self) -> None:
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.execute(
                    text(
                        "SELECT pg_advisory_unlock(hashtext(current_schema() || ':cogreal:dispatch:' || :r))"
                    ),
                    {"r": self.robot_id},
                )
                conn.commit()
            conn.close()
