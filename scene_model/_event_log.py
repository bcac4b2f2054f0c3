"""``EventLog``: the durable event sequence (``agent_event``) shared by every process on one store.

A publish is one short transaction: an insert that takes the next ``seq`` from the database and, on
PostgreSQL, ``pg_notify(channel, seq)`` in the same transaction (delivered at commit). PostgreSQL
hands out sequence numbers at insert, not at commit, so two concurrent publishers could commit out
of order and a reader that asked for ``seq > last`` in between would skip the later-committing lower
number for ever; publishers therefore serialise on a transaction-level advisory lock, which makes
commit order the ``seq`` order (the lock is released after the commit is visible). On SQLite the
write lock (``BEGIN IMMEDIATE``) does the same. Readers ask for ``seq > last`` and see every event once,
in order.

A state change reports itself in its own transaction (the outbox pattern): ``append_in(conn, draft)``
writes the event row on the change's connection, last, so the change and its event commit together
or not at all (``AgentStateStore`` does this for proposals and missions); ``watch`` callbacks hear
of every committed append of this process (a feed to wake).

``EventListener`` is the PostgreSQL wake-up: ``LISTEN`` on a dedicated connection; ``wait(timeout)``
returns as soon as a notification arrives (any process), else after ``timeout``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sqlalchemy import Connection, text

from ._db import mapped_db_errors
from ._errors import StoreUnavailableError

if TYPE_CHECKING:
    from ._agent_store import AgentStateStore

_COLS = "seq, type, session_id, timestamp, body_json"
_INSERT = "INSERT INTO agent_event (type, session_id, timestamp, dedupe, size, body_json) "
_PG_INSERT = (
    _INSERT + "SELECT CAST(:ty AS VARCHAR), CAST(:s AS VARCHAR), CAST(:t AS DOUBLE PRECISION), "
    "CAST(:d AS VARCHAR), CAST(:n AS INTEGER), CAST(:b AS TEXT) FROM (SELECT "
    "pg_advisory_xact_lock(hashtext(current_schema() || ':cogreal:events'))) AS lock "
    "ON CONFLICT (dedupe) DO NOTHING RETURNING seq, pg_notify(:c, CAST(seq AS TEXT))"
)
_SQLITE_INSERT = _INSERT + "VALUES (:ty, :s, :t, :d, :n, :b) ON CONFLICT (dedupe) DO NOTHING RETURNING seq"


@dataclass(frozen=True)
class EventDraft:
    """An event to be written in the transaction of the change it reports (``append_in``)."""

    type: str
    data: dict[str, Any]
    session_id: str | None
    timestamp: float
    dedupe: str | None = None


@dataclass(frozen=True)
class EventRecord(EventDraft):
    """A stored event: the draft and the ``seq`` the database gave it."""

    seq: int = 0


def _record(row: Any) -> EventRecord:
    return EventRecord(
        seq=int(row[0]), type=str(row[1]), session_id=row[2], timestamp=float(row[3]), data=json.loads(row[4])
    )


class EventLog:
    """The ``agent_event`` table of an ``AgentStateStore``'s database."""

    def __init__(self, state: AgentStateStore) -> None:
        self.state = state
        self.backend = state.backend
        self._channel: str | None = None
        self._watchers: list[Callable[[int], None]] = []

    @property
    def channel(self) -> str:
        """The NOTIFY channel: one per PostgreSQL schema (a store), at most 63 bytes."""
        if self._channel is None:
            with mapped_db_errors("event channel"), self.state._rd() as conn:
                schema = str(conn.execute(text("SELECT current_schema()")).scalar())
            self._channel = f"cogreal_event:{schema}"[:63]
        return self._channel

    def watch(self, callback: Callable[[int], None]) -> None:
        """Call ``callback(n)`` after every commit of this process that wrote ``n`` new events."""
        self._watchers.append(callback)

    def appended(self, n: int) -> None:
        for callback in list(self._watchers):
            callback(n)

    def append(
        self,
        type_: str,
        data: dict[str, Any],
        *,
        session_id: str | None,
        timestamp: float,
        dedupe: str | None = None,
    ) -> tuple[int, bool]:
        """Insert one event in a transaction of its own; returns (its seq, True) or, when ``dedupe``
        names a stored event, (that event's seq, False) and nothing new is written or notified."""
        draft = EventDraft(type_, data, session_id, timestamp, dedupe)
        with mapped_db_errors("publish event"), self.state._tx() as conn:
            seq, new = self.append_in(conn, draft)
        if new:
            self.appended(1)
        return seq, new

    def append_in(self, conn: Connection, d: EventDraft) -> tuple[int, bool]:
        """Insert one event inside the caller's transaction (its last statement: on PostgreSQL it takes
        the publish lock, held to the commit)."""
        body = json.dumps(d.data, separators=(",", ":"))
        args = {"ty": d.type, "s": d.session_id, "t": d.timestamp, "d": d.dedupe, "n": len(body), "b": body}
        if (
            self.backend == "postgresql"
        ):  # one statement: the lock (before the insert draws its seq), the row, NOTIFY
            sql = _PG_INSERT
            args["c"] = self.channel
        else:
            sql = _SQLITE_INSERT
        seq = conn.execute(text(sql), args).scalar()
        if seq is None:
            old = conn.execute(
                text("SELECT seq FROM agent_event WHERE dedupe = :d"), {"d": d.dedupe}
            ).scalar_one()
            return int(old), False
        return int(seq), True

    def since(self, seq: int, limit: int = 1000) -> list[EventRecord]:
        """Stored events after ``seq``, oldest first, at most ``limit``."""
        with mapped_db_errors("read events"), self.state._rd() as conn:
            rows = conn.execute(
                text(f"SELECT {_COLS} FROM agent_event WHERE seq > :s ORDER BY seq LIMIT :n"),
                {"s": seq, "n": limit},
            ).all()
        return [_record(r) for r in rows]

    def last_key(self, prefix: str) -> str | None:
        """The ``dedupe`` key starting with ``prefix`` of the newest event that has one."""
        with mapped_db_errors("read events"), self.state._rd() as conn:
            v = conn.execute(
                text(
                    "SELECT dedupe FROM agent_event WHERE substr(dedupe, 1, :n) = :p ORDER BY seq DESC LIMIT 1"
                ),
                {"n": len(prefix), "p": prefix},
            ).scalar()
        return None if v is None else str(v)

    def bounds(self) -> tuple[int | None, int | None, int]:
        """(oldest seq, newest seq, stored bytes)."""
        with mapped_db_errors("read events"), self.state._rd() as conn:
            row = conn.execute(
                text("SELECT min(seq), max(seq), coalesce(sum(size), 0) FROM agent_event")
            ).one()
        return (
            None if row[0] is None else int(row[0]),
            None if row[1] is None else int(row[1]),
            int(row[2]),
        )

    def prune(self, keep: int, max_bytes: int | None) -> int:
        """Delete the oldest events beyond the newest ``keep`` and beyond ``max_bytes`` of bodies (the
        newest event is always kept, so the sequence never restarts); returns how many went."""
        with mapped_db_errors("prune events"), self.state._tx() as conn:
            cut = _cut(conn, keep, max_bytes)
            if cut is None:
                return 0
            return int(conn.execute(text("DELETE FROM agent_event WHERE seq < :c"), {"c": cut}).rowcount or 0)

    def listener(self) -> EventListener:
        return EventListener(self)


def _cut(conn: Connection, keep: int, max_bytes: int | None) -> int | None:
    """The oldest seq to keep, or None when nothing is over the limits."""
    by_count = conn.execute(
        text("SELECT seq FROM agent_event ORDER BY seq DESC LIMIT 1 OFFSET :k"), {"k": max(keep, 1) - 1}
    ).scalar()
    cut = None if by_count is None else int(by_count)
    if max_bytes is not None:
        by_bytes = conn.execute(
            text(
                "SELECT min(seq) FROM (SELECT seq, sum(size) OVER (ORDER BY seq DESC) AS total "
                "FROM agent_event) t WHERE total <= :m"
            ),
            {"m": max_bytes},
        ).scalar()
        if by_bytes is None:  # even the newest event alone is over: keep just it
            by_bytes = conn.execute(text("SELECT max(seq) FROM agent_event")).scalar()
        if by_bytes is not None:
            cut = int(by_bytes) if cut is None else max(cut, int(by_bytes))
    return cut


class EventListener:
    """PostgreSQL ``LISTEN`` on a connection of its own (taken out of the pool); on SQLite ``wait``
    just sleeps (the feed polls)."""

    def __init__(self, log: EventLog) -> None:
        self._log = log
        self._conn: Any = None
        if log.backend == "postgresql":
            channel = log.channel
            with mapped_db_errors("listen for events"):
                fairy = log.state._engine.raw_connection()
                fairy.detach()  # ours until close(): the pool never hands it out again
                conn = fairy.dbapi_connection
                assert conn is not None
                conn.autocommit = True
                quoted = '"' + channel.replace('"', '""') + '"'
                conn.execute(f"LISTEN {quoted}")
                self._conn = conn
                self._fairy = fairy

    def wait(self, timeout: float) -> int:
        """Block until a notification arrives or ``timeout`` passes; returns how many arrived."""
        if self._conn is None:
            return 0
        n = 0
        try:
            for _ in self._conn.notifies(timeout=timeout, stop_after=1):
                n += 1
        except Exception as exc:  # psycopg.OperationalError: the connection is gone
            raise StoreUnavailableError(f"listen for events: {exc}") from exc
        return n

    def close(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.close()
