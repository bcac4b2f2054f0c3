"""``AgentStateStore``: the agent's state (proposals, outbox, missions, sessions) in the store's database.

Every state change is one short transaction; a proposal leaves ``pending`` only through a conditional
``UPDATE ... WHERE state = 'pending' ... RETURNING`` (SQLite >= 3.35 and PostgreSQL), so of several
processes accepting the same proposal at once exactly one gets a row back. The accepting transaction
also inserts the proposal's ``dispatch_outbox`` row; a dispatcher claims a row with another
conditional update (``queued`` -> ``sending``) before it talks to the robot, so no row is sent twice.

On PostgreSQL one dispatcher per robot is elected with a session-level advisory lock held on a
dedicated connection (``DispatchLease``): when its process dies the server drops the connection, the
lock is free, and the next worker that asks takes over. On SQLite the lease is always granted: the
same code, one serving process.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.pool import StaticPool

from ._agent_records import (
    _O_COLS,
    _P_COLS,
    MISSION_TERMINAL,
    PROPOSAL_STATES,
    MissionRecord,
    OutboxRecord,
    ProposalRecord,
    SessionRecord,
    _outbox,
    _proposal,
    proposal_key,
)
from ._db import mapped_db_errors, store_backend
from ._dispatch_lease import DispatchLease
from ._errors import StoreRuntimeError
from ._event_log import EventLog
from ._migrate import ensure_schema, stored_schema_version
from ._tables import STORE_SCHEMA_VERSION


class AgentStateStore:
    """The agent's state in a SQL database (``sqlite:///FILE``, ``sqlite://`` in memory, PostgreSQL)."""

    def __init__(self, url: str, *, lock_timeout_s: float = 5.0) -> None:
        self.url = url
        self.backend, self.in_memory = store_backend(url)  # the same URL rules as SceneStore
        self._lock_timeout_s = lock_timeout_s
        self._mem_lock = threading.Lock()
        with mapped_db_errors("open agent state"):
            self._engine = self._make_engine(url)
            self._reader = self._make_reader(url)
            with self._tx() as conn:
                if self.backend == "postgresql":  # the store's own migration lock (SceneStore._write_tx)
                    conn.execute(
                        text("SELECT pg_advisory_xact_lock(hashtext(current_schema() || ':cogreal:'))")
                    )
                if stored_schema_version(conn) != STORE_SCHEMA_VERSION:
                    ensure_schema(conn, self.backend)

    def _make_engine(self, url: str) -> Engine:
        if self.backend == "postgresql":
            eng = create_engine(url, connect_args={"connect_timeout": 5}, pool_size=4, max_overflow=8)
            ms = max(1, int(self._lock_timeout_s * 1000))

            @event.listens_for(eng, "connect")
            def _pg_connect(dbapi_conn: Any, _rec: Any) -> None:
                with dbapi_conn.cursor() as cur:
                    cur.execute(f"SET lock_timeout = '{ms}ms'")
                dbapi_conn.commit()

            return eng
        busy_ms = int(self._lock_timeout_s * 1000)
        kw: dict[str, Any] = {"connect_args": {"check_same_thread": False, "timeout": 0}}
        if self.in_memory:
            kw["poolclass"] = StaticPool
        eng = create_engine(url, **kw)

        @event.listens_for(eng, "connect")
        def _on_connect(dbapi_conn: Any, _rec: Any) -> None:
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout={busy_ms}")
            if not self.in_memory:
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        @event.listens_for(eng, "begin")
        def _on_begin(conn: Connection) -> None:
            conn.exec_driver_sql("BEGIN IMMEDIATE")

        return eng

    def _make_reader(self, url: str) -> Engine:
        """Single statements without a transaction (one round trip): every read here is one statement."""
        if self.in_memory:
            return self._engine  # one shared in-memory database
        if self.backend == "postgresql":
            return self._engine.execution_options(isolation_level="AUTOCOMMIT")
        eng = create_engine(url, connect_args={"check_same_thread": False, "timeout": 0})
        busy_ms = int(self._lock_timeout_s * 1000)

        @event.listens_for(eng, "connect")
        def _on_connect(dbapi_conn: Any, _rec: Any) -> None:
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout={busy_ms}")
            cur.close()

        return eng

    @contextlib.contextmanager
    def _tx(self) -> Iterator[Connection]:
        """One write transaction (SQLite ``BEGIN IMMEDIATE``)."""
        lock = self._mem_lock if self.in_memory else contextlib.nullcontext()
        with lock, self._engine.begin() as conn:
            yield conn

    @contextlib.contextmanager
    def _rd(self) -> Iterator[Connection]:
        """One read statement."""
        if self.in_memory:
            with self._tx() as conn:
                yield conn
            return
        with self._reader.connect() as conn:
            yield conn

    def close(self) -> None:
        self._engine.dispose()
        if self._reader is not self._engine:
            self._reader.dispose()

    # -- proposals ------------------------------------------------------------------------------
    def create_proposal(
        self,
        *,
        scene_id: str,
        session_id: str,
        scene_version: int,
        created_at: float,
        expires_at: float,
        message: str,
        body: dict[str, Any],
    ) -> tuple[ProposalRecord, list[ProposalRecord]]:
        """Insert a pending proposal; the session's older pending ones become ``superseded`` in the
        same transaction. Returns (the new one, the superseded ones)."""
        with mapped_db_errors("create proposal"), self._tx() as conn:
            sup = conn.execute(
                text(
                    "UPDATE agent_proposal SET state = 'superseded', message = :m, updated_at = :t, "
                    "row_version = row_version + 1 WHERE session_id = :s AND state = 'pending' "
                    f"RETURNING {_P_COLS}"
                ),
                {"m": "replaced by a newer proposal", "t": created_at, "s": session_id},
            ).all()
            row = conn.execute(
                text(
                    "INSERT INTO agent_proposal (scene_id, session_id, state, message, scene_version, "
                    "created_at, expires_at, updated_at, mission_id, row_version, body_json) VALUES "
                    "(:sc, :s, 'pending', :m, :v, :c, :e, :c, NULL, 1, :b) "
                    f"RETURNING {_P_COLS}"
                ),
                {
                    "sc": scene_id,
                    "s": session_id,
                    "m": message,
                    "v": scene_version,
                    "c": created_at,
                    "e": expires_at,
                    "b": json.dumps(body, separators=(",", ":")),
                },
            ).one()
        return _proposal(row), sorted((_proposal(r) for r in sup), key=lambda r: r.created_at)

    def get_proposal(self, proposal_id: str) -> ProposalRecord | None:
        key = proposal_key(proposal_id)
        if key is None:
            return None
        with mapped_db_errors("read proposal"), self._rd() as conn:
            row = conn.execute(
                text(f"SELECT {_P_COLS} FROM agent_proposal WHERE id = :i"), {"i": key}
            ).first()
        return None if row is None else _proposal(row)

    def list_proposals(self, session_id: str | None = None, state: str | None = None) -> list[ProposalRecord]:
        where, args = [], {}
        if session_id is not None:
            where.append("session_id = :s")
            args["s"] = session_id
        if state is not None:
            where.append("state = :st")
            args["st"] = state
        clause = (" WHERE " + " AND ".join(where)) if where else ""
        with mapped_db_errors("list proposals"), self._rd() as conn:
            rows = conn.execute(text(f"SELECT {_P_COLS} FROM agent_proposal{clause} ORDER BY id"), args).all()
        return [_proposal(r) for r in rows]

    def move_proposal(
        self, proposal_id: str, to_state: str, message: str, now: float, *, unexpired: bool = False
    ) -> ProposalRecord | None:
        """``pending`` -> ``to_state`` if it is still pending (and, with ``unexpired``, not past its
        expiry at ``now``); None when another writer moved it first."""
        return self._move(proposal_id, to_state, message, now, unexpired=unexpired, robot_id=None)

    def accept_proposal(
        self, proposal_id: str, message: str, now: float, robot_id: str
    ) -> ProposalRecord | None:
        """``pending`` -> ``accepted`` and the outbox row, in one transaction; None when it was not
        pending (or had expired at ``now``): then nothing is queued."""
        return self._move(proposal_id, "accepted", message, now, unexpired=True, robot_id=robot_id)

    def _move(
        self,
        proposal_id: str,
        to_state: str,
        message: str,
        now: float,
        *,
        unexpired: bool,
        robot_id: str | None,
    ) -> ProposalRecord | None:
        if to_state not in PROPOSAL_STATES or to_state == "pending":
            raise StoreRuntimeError(f"no proposal move to {to_state!r}", field="state")
        key = proposal_key(proposal_id)
        if key is None:
            return None
        cond = " AND expires_at > :t" if unexpired else ""
        with mapped_db_errors("move proposal"), self._tx() as conn:
            row = conn.execute(
                text(
                    "UPDATE agent_proposal SET state = :to, message = :m, updated_at = :t, "
                    f"row_version = row_version + 1 WHERE id = :i AND state = 'pending'{cond} "
                    f"RETURNING {_P_COLS}"
                ),
                {"to": to_state, "m": message, "t": now, "i": key},
            ).first()
            if row is not None and robot_id is not None:
                conn.execute(
                    text(
                        "INSERT INTO dispatch_outbox (proposal_id, robot_id, state, created_at) "
                        "VALUES (:p, :r, 'queued', :t)"
                    ),
                    {"p": proposal_id, "r": robot_id, "t": now},
                )
        return None if row is None else _proposal(row)

    def update_pending_body(
        self, proposal_id: str, body: dict[str, Any], scene_version: int, now: float
    ) -> ProposalRecord | None:
        """Replace a pending proposal's body (re-validation); None when it is no longer pending."""
        key = proposal_key(proposal_id)
        if key is None:
            return None
        with mapped_db_errors("update proposal"), self._tx() as conn:
            row = conn.execute(
                text(
                    "UPDATE agent_proposal SET body_json = :b, scene_version = :v, updated_at = :t, "
                    "row_version = row_version + 1 WHERE id = :i AND state = 'pending' "
                    f"RETURNING {_P_COLS}"
                ),
                {"b": json.dumps(body, separators=(",", ":")), "v": scene_version, "t": now, "i": key},
            ).first()
        return None if row is None else _proposal(row)

    def set_proposal_mission(self, proposal_id: str, mission_id: str, now: float) -> ProposalRecord | None:
        key = proposal_key(proposal_id)
        if key is None:
            return None
        with mapped_db_errors("set mission"), self._tx() as conn:
            row = conn.execute(
                text(
                    "UPDATE agent_proposal SET mission_id = :mi, updated_at = :t, row_version = row_version + 1 "
                    f"WHERE id = :i AND state = 'accepted' RETURNING {_P_COLS}"
                ),
                {"mi": mission_id, "t": now, "i": key},
            ).first()
        return None if row is None else _proposal(row)

    def expire_due(self, now: float, message: str) -> list[ProposalRecord]:
        """Every pending proposal past its expiry becomes ``expired`` (one statement)."""
        with mapped_db_errors("expire proposals"), self._tx() as conn:
            rows = conn.execute(
                text(
                    "UPDATE agent_proposal SET state = 'expired', message = :m, updated_at = :t, "
                    "row_version = row_version + 1 WHERE state = 'pending' AND expires_at <= :t "
                    f"RETURNING {_P_COLS}"
                ),
                {"m": message, "t": now},
            ).all()
        return sorted((_proposal(r) for r in rows), key=lambda r: r.created_at)

    def next_expiry(self) -> float | None:
        with mapped_db_errors("read proposals"), self._rd() as conn:
            v = conn.execute(
                text("SELECT min(expires_at) FROM agent_proposal WHERE state = 'pending'")
            ).scalar()
        return None if v is None else float(v)

    def prune_proposals(self, before: float) -> list[str]:
        """Delete finished proposals created before ``before`` (their outbox rows go with them)."""
        with mapped_db_errors("prune proposals"), self._tx() as conn:
            rows = conn.execute(
                text("DELETE FROM agent_proposal WHERE state <> 'pending' AND created_at < :b RETURNING id"),
                {"b": before},
            ).all()
            ids = [f"p{r[0]}" for r in rows]
            for pid in ids:
                conn.execute(
                    text("DELETE FROM dispatch_outbox WHERE proposal_id = :p AND state <> 'queued'"),
                    {"p": pid},
                )
        return sorted(ids, key=lambda s: int(s[1:]))

    # -- outbox ---------------------------------------------------------------------------------
    def outbox(self, proposal_id: str) -> OutboxRecord | None:
        with mapped_db_errors("read outbox"), self._rd() as conn:
            row = conn.execute(
                text(f"SELECT {_O_COLS} FROM dispatch_outbox WHERE proposal_id = :p"), {"p": proposal_id}
            ).first()
        return None if row is None else _outbox(row)

    def outbox_rows(self, robot_id: str | None = None, state: str | None = None) -> list[OutboxRecord]:
        where, args = [], {}
        if robot_id is not None:
            where.append("robot_id = :r")
            args["r"] = robot_id
        if state is not None:
            where.append("state = :s")
            args["s"] = state
        clause = (" WHERE " + " AND ".join(where)) if where else ""
        with mapped_db_errors("read outbox"), self._rd() as conn:
            rows = conn.execute(
                text(f"SELECT {_O_COLS} FROM dispatch_outbox{clause} ORDER BY id"), args
            ).all()
        return [_outbox(r) for r in rows]

    def claim_queued(
        self, robot_id: str, worker: str, now: float, limit: int = 64, *, not_before: float | None = None
    ) -> list[OutboxRecord]:
        """Claim this robot's queued rows for ``worker`` (``queued`` -> ``sending``), oldest first;
        with ``not_before``, only rows queued at or after it."""
        cond = "" if not_before is None else " AND created_at >= :nb"
        with mapped_db_errors("claim outbox"), self._tx() as conn:
            rows = conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'sending', claimed_by = :w, claimed_at = :t "
                    f"WHERE id IN (SELECT id FROM dispatch_outbox WHERE robot_id = :r AND state = 'queued'{cond} "
                    f"ORDER BY id LIMIT :n) AND state = 'queued' RETURNING {_O_COLS}"
                ),
                {"w": worker, "t": now, "r": robot_id, "n": limit, "nb": not_before},
            ).all()
        return sorted((_outbox(r) for r in rows), key=lambda r: r.outbox_id)

    def fail_queued_one(self, proposal_id: str, now: float, reason: str) -> bool:
        """One proposal's row, if still queued, becomes ``failed``; False when it was claimed first."""
        with mapped_db_errors("expire outbox"), self._tx() as conn:
            n = conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'failed', finished_at = :t, error = :e "
                    "WHERE proposal_id = :p AND state = 'queued'"
                ),
                {"t": now, "e": reason, "p": proposal_id},
            ).rowcount
        return bool(n)

    def fail_stale_queued(self, robot_id: str, before: float, now: float, reason: str) -> list[OutboxRecord]:
        """Queued rows older than ``before`` become ``failed`` (never sent)."""
        with mapped_db_errors("expire outbox"), self._tx() as conn:
            rows = conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'failed', finished_at = :t, error = :e "
                    f"WHERE robot_id = :r AND state = 'queued' AND created_at < :b RETURNING {_O_COLS}"
                ),
                {"t": now, "e": reason, "r": robot_id, "b": before},
            ).all()
        return [_outbox(r) for r in rows]

    def claim_queued_one(self, proposal_id: str, worker: str, now: float) -> OutboxRecord | None:
        """Claim one proposal's queued row; None when it is not queued (claimed or sent already)."""
        with mapped_db_errors("claim outbox"), self._tx() as conn:
            row = conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'sending', claimed_by = :w, claimed_at = :t "
                    f"WHERE proposal_id = :p AND state = 'queued' RETURNING {_O_COLS}"
                ),
                {"w": worker, "t": now, "p": proposal_id},
            ).first()
        return None if row is None else _outbox(row)

    def finish_outbox(
        self,
        outbox_id: int,
        *,
        sent: bool,
        now: float,
        mission_id: str | None = None,
        error: str | None = None,
    ) -> None:
        with mapped_db_errors("finish outbox"), self._tx() as conn:
            conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = :s, finished_at = :t, mission_id = :m, error = :e "
                    "WHERE id = :i AND state = 'sending'"
                ),
                {"s": "sent" if sent else "failed", "t": now, "m": mission_id, "e": error, "i": outbox_id},
            )

    def complete_release(
        self,
        outbox_id: int,
        *,
        now: float,
        mission_id: str,
        robot_id: str,
        adapter: str,
        worker: str,
        state: str,
        cause: str | None,
        body: dict[str, Any],
        proposal_id: str,
    ) -> ProposalRecord | None:
        """One transaction: the row is ``sent``, the mission recorded, the proposal names its mission."""
        key = proposal_key(proposal_id)
        with mapped_db_errors("complete release"), self._tx() as conn:
            conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'sent', finished_at = :t, mission_id = :m "
                    "WHERE id = :i AND state = 'sending'"
                ),
                {"t": now, "m": mission_id, "i": outbox_id},
            )
            self._record_mission(
                conn,
                proposal_id=proposal_id,
                mission_id=mission_id,
                robot_id=robot_id,
                adapter=adapter,
                worker=worker,
                state=state,
                cause=cause,
                now=now,
                body=body,
            )
            row = conn.execute(
                text(
                    "UPDATE agent_proposal SET mission_id = :mi, updated_at = :t, row_version = row_version + 1 "
                    f"WHERE id = :i AND state = 'accepted' RETURNING {_P_COLS}"
                ),
                {"mi": mission_id, "t": now, "i": key},
            ).first()
        return None if row is None else _proposal(row)

    def fail_in_flight(self, robot_id: str, now: float, reason: str) -> list[OutboxRecord]:
        """Rows a dead dispatcher had claimed but not finished become ``failed`` (never re-sent: the
        robot may have received them). Called by a dispatcher when it takes the lease."""
        with mapped_db_errors("recover outbox"), self._tx() as conn:
            rows = conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'failed', finished_at = :t, error = :e "
                    f"WHERE robot_id = :r AND state = 'sending' RETURNING {_O_COLS}"
                ),
                {"t": now, "e": reason, "r": robot_id},
            ).all()
        return [_outbox(r) for r in rows]

    # -- missions -------------------------------------------------------------------------------
    def record_mission(
        self,
        *,
        proposal_id: str,
        mission_id: str,
        robot_id: str,
        adapter: str,
        worker: str,
        state: str,
        cause: str | None,
        now: float,
        body: dict[str, Any],
    ) -> None:
        """Insert or update the mission of ``proposal_id``, appending a history entry on a state change."""
        with mapped_db_errors("record mission"), self._tx() as conn:
            self._record_mission(
                conn,
                proposal_id=proposal_id,
                mission_id=mission_id,
                robot_id=robot_id,
                adapter=adapter,
                worker=worker,
                state=state,
                cause=cause,
                now=now,
                body=body,
            )

    @staticmethod
    def _record_mission(
        conn: Connection,
        *,
        proposal_id: str,
        mission_id: str,
        robot_id: str,
        adapter: str,
        worker: str,
        state: str,
        cause: str | None,
        now: float,
        body: dict[str, Any],
    ) -> None:
        entry = {"t": now, "state": state, "cause": cause}
        b = json.dumps(body, separators=(",", ":"))
        args = {
            "p": proposal_id,
            "mi": mission_id,
            "r": robot_id,
            "a": adapter,
            "w": worker,
            "s": state,
            "c": cause,
            "t": now,
            "h": json.dumps([entry]),
            "b": b,
        }
        inserted = conn.execute(
            text(
                "INSERT INTO agent_mission (proposal_id, mission_id, robot_id, adapter, worker, state, "
                "cause, started_at, updated_at, row_version, history_json, body_json) VALUES "
                "(:p, :mi, :r, :a, :w, :s, :c, :t, :t, 1, :h, :b) "
                "ON CONFLICT (proposal_id) DO NOTHING RETURNING proposal_id"
            ),
            args,
        ).first()
        if inserted is not None:
            return
        lock = " FOR UPDATE" if conn.dialect.name == "postgresql" else ""
        row = conn.execute(
            text(f"SELECT state, history_json FROM agent_mission WHERE proposal_id = :p{lock}"),
            {"p": proposal_id},
        ).one()
        if row[0] in MISSION_TERMINAL and state not in MISSION_TERMINAL:
            return  # a late report of an earlier state never reopens an ended mission
        hist = json.loads(row[1])
        if row[0] != state:
            hist.append(entry)
        conn.execute(
            text(
                "UPDATE agent_mission SET state = :s, cause = :c, updated_at = :t, "
                "row_version = row_version + 1, history_json = :h, body_json = :b WHERE proposal_id = :p"
            ),
            {"s": state, "c": cause, "t": now, "h": json.dumps(hist), "b": b, "p": proposal_id},
        )

    def missions(
        self, robot_id: str | None = None, states: Sequence[str] | None = None
    ) -> list[MissionRecord]:
        return self._missions("", {}, robot_id, states)

    def mission_of(self, proposal_id: str) -> MissionRecord | None:
        got = self._missions(" WHERE proposal_id = :p", {"p": proposal_id}, None, None)
        return got[0] if got else None

    def _missions(
        self, where: str, args: dict[str, Any], robot_id: str | None, states: Sequence[str] | None
    ) -> list[MissionRecord]:
        with mapped_db_errors("read missions"), self._rd() as conn:
            rows = conn.execute(
                text(
                    "SELECT proposal_id, mission_id, robot_id, adapter, worker, state, cause, history_json, "
                    f"body_json FROM agent_mission{where} ORDER BY started_at, proposal_id"
                ),
                args,
            ).all()
        out = [
            MissionRecord(r[0], r[1], r[2], r[3], r[4], r[5], r[6], json.loads(r[7]), json.loads(r[8]))
            for r in rows
        ]
        return [
            m
            for m in out
            if (robot_id is None or m.robot_id == robot_id) and (states is None or m.state in states)
        ]

    # -- sessions -------------------------------------------------------------------------------
    def save_session(
        self, session_id: str, *, scene_id: str, owner: str | None, now: float, body: dict[str, Any]
    ) -> int:
        """Write the session; returns its new ``row_version``."""
        b = json.dumps(body, separators=(",", ":"))
        args = {"sc": scene_id, "o": owner, "t": now, "b": b, "s": session_id}
        with mapped_db_errors("save session"), self._tx() as conn:
            v = conn.execute(
                text(
                    "UPDATE agent_session SET scene_id = :sc, owner = :o, updated_at = :t, "
                    "row_version = row_version + 1, body_json = :b WHERE session_id = :s RETURNING row_version"
                ),
                args,
            ).scalar()
            if v is None:
                conn.execute(
                    text(
                        "INSERT INTO agent_session (session_id, scene_id, owner, updated_at, row_version, "
                        "body_json) VALUES (:s, :sc, :o, :t, 1, :b)"
                    ),
                    args,
                )
                v = 1
        return int(v)

    def session_version(self, session_id: str) -> int | None:
        """The stored ``row_version`` of a session (None: not stored): a cache's freshness check."""
        with mapped_db_errors("read session"), self._rd() as conn:
            v = conn.execute(
                text("SELECT row_version FROM agent_session WHERE session_id = :s"), {"s": session_id}
            ).scalar()
        return None if v is None else int(v)

    def load_session(self, session_id: str) -> SessionRecord | None:
        with mapped_db_errors("read session"), self._rd() as conn:
            row = conn.execute(
                text(
                    "SELECT session_id, scene_id, owner, row_version, body_json FROM agent_session "
                    "WHERE session_id = :s"
                ),
                {"s": session_id},
            ).first()
        if row is None:
            return None
        return SessionRecord(row[0], row[1], row[2], int(row[3]), json.loads(row[4]))

    def delete_session(self, session_id: str) -> bool:
        with mapped_db_errors("delete session"), self._tx() as conn:
            n = conn.execute(
                text("DELETE FROM agent_session WHERE session_id = :s"), {"s": session_id}
            ).rowcount
        return bool(n)

    # -- dispatcher election ----------------------------------------------------------------------
    def lease(self, robot_id: str) -> DispatchLease:
        return DispatchLease(self._engine, self.backend, robot_id)

    # -- events ---------------------------------------------------------------------------------
    def event_log(self) -> EventLog:
        """The durable event sequence in this database (``agent_event``)."""
        return EventLog(self)
