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
    MISSION_ACTIVE,
    PROPOSAL_STATES,
    Emit,
    MissionBrief,
    MissionRecord,
    MissionWrite,
    OutboxRecord,
    ProposalRecord,
    SessionRecord,
    _outbox,
    _proposal,
    mission_brief,
    proposal_key,
)
from ._agent_sql import _CLAIM, _FAIL, _SET_STATE, _json, _record_mission, _where
from ._db import mapped_db_errors, store_backend
from ._dispatch_lease import DispatchLease
from ._errors import StoreRuntimeError
from ._event_log import EventDraft, EventLog
from ._migrate import ensure_schema, stored_schema_version
from ._tables import STORE_SCHEMA_VERSION


class AgentStateStore:
    """The agent's state in a SQL database (``sqlite:///FILE``, ``sqlite://`` in memory, PostgreSQL)."""

    def __init__(self, url: str, *, lock_timeout_s: float = 5.0) -> None:
        self.url = url
        self.backend, self.in_memory = store_backend(url)  # the same URL rules as SceneStore
        self._lock_timeout_s = lock_timeout_s
        self._mem_lock = threading.Lock()
        self._event_log: EventLog | None = None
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

    @contextlib.contextmanager
    def _change(self, what: str) -> Iterator[tuple[Connection, list[EventDraft]]]:
        """One write transaction whose events (the drafts the body appends) are written in it, last:
        the change and the events that report it commit together or not at all."""
        drafts: list[EventDraft] = []
        log = self.event_log()
        with mapped_db_errors(what), self._tx() as conn:
            yield conn, drafts
            new = sum(log.append_in(conn, d)[1] for d in drafts)
        if new:
            log.appended(new)

    @staticmethod
    def _proposals(
        conn: Connection, sql: str, args: dict[str, Any], drafts: list[EventDraft], emit: Emit | None
    ) -> list[ProposalRecord]:
        """The proposals an ``UPDATE/INSERT ... RETURNING`` changed; their events (``emit``) drafted."""
        recs = [_proposal(r) for r in conn.execute(text(sql + f" RETURNING {_P_COLS}"), args).all()]
        recs.sort(key=lambda r: (r.created_at, int(r.proposal_id[1:])))
        if emit is not None:
            drafts.extend(emit(r) for r in recs)
        return recs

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
        emit: Emit | None = None,
    ) -> tuple[ProposalRecord, list[ProposalRecord]]:
        """Insert a pending proposal; the session's older pending ones become ``superseded`` in the
        same transaction. Returns (the new one, the superseded ones). ``emit``: each changed
        proposal's event, written in the same transaction (the superseded ones first)."""
        with self._change("create proposal") as (conn, drafts):
            sup = self._proposals(
                conn,
                _SET_STATE + "WHERE session_id = :s AND state = 'pending'",
                {"to": "superseded", "m": "replaced by a newer proposal", "t": created_at, "s": session_id},
                drafts,
                emit,
            )
            (rec,) = self._proposals(
                conn,
                "INSERT INTO agent_proposal (scene_id, session_id, state, message, scene_version, "
                "created_at, expires_at, updated_at, mission_id, row_version, body_json) VALUES "
                "(:sc, :s, 'pending', :m, :v, :c, :e, :c, NULL, 1, :b)",
                {
                    "sc": scene_id,
                    "s": session_id,
                    "m": message,
                    "v": scene_version,
                    "c": created_at,
                    "e": expires_at,
                    "b": _json(body),
                },
                drafts,
                emit,
            )
        return rec, sup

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
        clause, args = _where(session_id=session_id, state=state)
        with mapped_db_errors("list proposals"), self._rd() as conn:
            rows = conn.execute(text(f"SELECT {_P_COLS} FROM agent_proposal{clause} ORDER BY id"), args).all()
        return [_proposal(r) for r in rows]

    def move_proposal(
        self,
        proposal_id: str,
        to_state: str,
        message: str,
        now: float,
        *,
        unexpired: bool = False,
        emit: Emit | None = None,
    ) -> ProposalRecord | None:
        """``pending`` -> ``to_state`` if it is still pending (and, with ``unexpired``, not past its
        expiry at ``now``); None when another writer moved it first."""
        return self._move(proposal_id, to_state, message, now, unexpired=unexpired, robot_id=None, emit=emit)

    def accept_proposal(
        self, proposal_id: str, message: str, now: float, robot_id: str, *, emit: Emit | None = None
    ) -> ProposalRecord | None:
        """``pending`` -> ``accepted``, the outbox row and the event, in one transaction; None when it
        was not pending (or had expired at ``now``): then nothing is queued."""
        return self._move(proposal_id, "accepted", message, now, unexpired=True, robot_id=robot_id, emit=emit)

    def _move(
        self,
        proposal_id: str,
        to_state: str,
        message: str,
        now: float,
        *,
        unexpired: bool,
        robot_id: str | None,
        emit: Emit | None,
    ) -> ProposalRecord | None:
        if to_state not in PROPOSAL_STATES or to_state == "pending":
            raise StoreRuntimeError(f"no proposal move to {to_state!r}", field="state")
        key = proposal_key(proposal_id)
        if key is None:
            return None
        cond = " AND expires_at > :t" if unexpired else ""
        with self._change("move proposal") as (conn, drafts):
            got = self._proposals(
                conn,
                _SET_STATE + f"WHERE id = :i AND state = 'pending'{cond}",
                {"to": to_state, "m": message, "t": now, "i": key},
                drafts,
                emit,
            )
            if got and robot_id is not None:
                conn.execute(
                    text(
                        "INSERT INTO dispatch_outbox (proposal_id, robot_id, state, created_at) "
                        "VALUES (:p, :r, 'queued', :t)"
                    ),
                    {"p": proposal_id, "r": robot_id, "t": now},
                )
        return got[0] if got else None

    def update_pending_body(
        self,
        proposal_id: str,
        body: dict[str, Any],
        scene_version: int,
        now: float,
        *,
        emit: Emit | None = None,
    ) -> ProposalRecord | None:
        """Replace a pending proposal's body (re-validation); None when it is no longer pending."""
        key = proposal_key(proposal_id)
        if key is None:
            return None
        with self._change("update proposal") as (conn, drafts):
            got = self._proposals(
                conn,
                "UPDATE agent_proposal SET body_json = :b, scene_version = :v, updated_at = :t, "
                "row_version = row_version + 1 WHERE id = :i AND state = 'pending'",
                {"b": _json(body), "v": scene_version, "t": now, "i": key},
                drafts,
                emit,
            )
        return got[0] if got else None

    def expire_due(self, now: float, message: str, *, emit: Emit | None = None) -> list[ProposalRecord]:
        """Every pending proposal past its expiry becomes ``expired`` (one statement)."""
        with self._change("expire proposals") as (conn, drafts):
            return self._proposals(
                conn,
                _SET_STATE + "WHERE state = 'pending' AND expires_at <= :t",
                {"to": "expired", "m": message, "t": now},
                drafts,
                emit,
            )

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
        rows = self.outbox_rows(proposal_id=proposal_id)
        return rows[0] if rows else None

    def outbox_rows(
        self, robot_id: str | None = None, state: str | None = None, *, proposal_id: str | None = None
    ) -> list[OutboxRecord]:
        clause, args = _where(robot_id=robot_id, state=state, proposal_id=proposal_id)
        with mapped_db_errors("read outbox"), self._rd() as conn:
            rows = conn.execute(
                text(f"SELECT {_O_COLS} FROM dispatch_outbox{clause} ORDER BY id"), args
            ).all()
        return [_outbox(r) for r in rows]

    def _outbox_update(self, what: str, sql: str, args: dict[str, Any]) -> list[OutboxRecord]:
        with mapped_db_errors(what), self._tx() as conn:
            rows = conn.execute(text(sql + f" RETURNING {_O_COLS}"), args).all()
        return sorted((_outbox(r) for r in rows), key=lambda r: r.outbox_id)

    def claim_queued(
        self, robot_id: str, worker: str, now: float, limit: int = 64, *, not_before: float | None = None
    ) -> list[OutboxRecord]:
        """Claim this robot's queued rows for ``worker`` (``queued`` -> ``sending``), oldest first;
        with ``not_before``, only rows queued at or after it."""
        cond = "" if not_before is None else " AND created_at >= :nb"
        return self._outbox_update(
            "claim outbox",
            _CLAIM
            + f"WHERE id IN (SELECT id FROM dispatch_outbox WHERE robot_id = :r AND state = 'queued'{cond} "
            "ORDER BY id LIMIT :n) AND state = 'queued'",
            {"w": worker, "t": now, "r": robot_id, "n": limit, "nb": not_before},
        )

    def claim_queued_one(self, proposal_id: str, worker: str, now: float) -> OutboxRecord | None:
        """Claim one proposal's queued row; None when it is not queued (claimed or sent already)."""
        got = self._outbox_update(
            "claim outbox",
            _CLAIM + "WHERE proposal_id = :p AND state = 'queued'",
            {"w": worker, "t": now, "p": proposal_id},
        )
        return got[0] if got else None

    def fail_queued_one(self, proposal_id: str, now: float, reason: str) -> bool:
        """One proposal's row, if still queued, becomes ``failed``; False when it was claimed first."""
        return bool(
            self._outbox_update(
                "expire outbox",
                _FAIL + "WHERE proposal_id = :p AND state = 'queued'",
                {"t": now, "e": reason, "p": proposal_id},
            )
        )

    def fail_stale_queued(self, robot_id: str, before: float, now: float, reason: str) -> list[OutboxRecord]:
        """Queued rows older than ``before`` become ``failed`` (never sent)."""
        return self._outbox_update(
            "expire outbox",
            _FAIL + "WHERE robot_id = :r AND state = 'queued' AND created_at < :b",
            {"t": now, "e": reason, "r": robot_id, "b": before},
        )

    def fail_in_flight(self, robot_id: str, now: float, reason: str) -> list[OutboxRecord]:
        """Rows a dead dispatcher had claimed but not finished become ``failed`` (never re-sent: the
        robot may have received them). Called by a dispatcher when it takes the lease."""
        return self._outbox_update(
            "recover outbox",
            _FAIL + "WHERE robot_id = :r AND state = 'sending'",
            {"t": now, "e": reason, "r": robot_id},
        )

    def fail_sending(self, outbox_id: int, now: float, error: str) -> None:
        """A claimed row whose send failed (the robot refused it) becomes ``failed``."""
        self._outbox_update(
            "finish outbox",
            _FAIL + "WHERE id = :i AND state = 'sending'",
            {"t": now, "e": error, "i": outbox_id},
        )

    def complete_release(
        self,
        outbox_id: int,
        *,
        now: float,
        mission: MissionWrite,
        emit: Emit | None = None,
        event: EventDraft | None = None,
    ) -> ProposalRecord | None:
        """One transaction: the row is ``sent``, the mission recorded, the proposal names its mission,
        and their events (``event``: the mission's, ``emit``: the proposal's) written."""
        key = proposal_key(mission.proposal_id)
        with self._change("complete release") as (conn, drafts):
            conn.execute(
                text(
                    "UPDATE dispatch_outbox SET state = 'sent', finished_at = :t, mission_id = :m "
                    "WHERE id = :i AND state = 'sending'"
                ),
                {"t": now, "m": mission.mission_id, "i": outbox_id},
            )
            if _record_mission(conn, mission, now) and event is not None:
                drafts.append(event)
            got = self._proposals(
                conn,
                "UPDATE agent_proposal SET mission_id = :mi, updated_at = :t, row_version = row_version + 1 "
                "WHERE id = :i AND state = 'accepted'",
                {"mi": mission.mission_id, "t": now, "i": key},
                drafts,
                emit,
            )
        return got[0] if got else None

    # -- missions -------------------------------------------------------------------------------
    def record_mission(self, mission: MissionWrite, now: float, *, event: EventDraft | None = None) -> bool:
        """Insert or update a proposal's mission, appending a history entry on a state change, and
        write ``event`` in the same transaction; False (and no event) when the report was ignored: a
        late report of an earlier state never reopens an ended mission."""
        with self._change("record mission") as (conn, drafts):
            done = _record_mission(conn, mission, now)
            if done and event is not None:
                drafts.append(event)
        return done

    def missions(
        self,
        robot_id: str | None = None,
        states: Sequence[str] | None = None,
        *,
        mission_id: str | None = None,
    ) -> list[MissionRecord]:
        """Stored missions, oldest first (a mission id can name several: ids count per dispatcher)."""
        clause, args = _where(robot_id=robot_id, mission_id=mission_id)
        out = self._missions(clause, args)
        return [m for m in out if states is None or m.state in states]

    def active_missions(
        self, kind: str | None = None, scene_id: str | None = None, *, ended_within_s: float = 0.0
    ) -> list[MissionBrief]:
        """The missions that have not ended (``accepted``, ``running``), oldest first, as briefs (kind,
        target ids, the scene of their proposal), optionally only of ``kind`` and of ``scene_id``.
        ``ended_within_s`` > 0: also those that ended within that many seconds of the newest mission
        update in the store (the tools' clock, whatever it is: no comparison with the reader's), so a
        reader that polls sees a short mission that started and ended between two of its polls. One read
        of those rows; a body that is not a mission's JSON is skipped. For readers outside the tools (the
        live mapper polls it)."""
        if not (ended_within_s >= 0.0 and ended_within_s < float("inf")):
            raise ValueError(f"ended_within_s must be finite and >= 0, got {ended_within_s}")
        marks = ", ".join(f":s{i}" for i in range(len(MISSION_ACTIVE)))
        args: dict[str, Any] = {f"s{i}": s for i, s in enumerate(MISSION_ACTIVE)}
        recent = ""
        if ended_within_s > 0.0:
            recent = " OR m.updated_at >= (SELECT MAX(updated_at) FROM agent_mission) - :w"
            args["w"] = ended_within_s
        with mapped_db_errors("read active missions"), self._rd() as conn:
            rows = conn.execute(
                text(
                    "SELECT m.proposal_id, m.mission_id, m.robot_id, m.state, m.started_at, m.body_json, "
                    "p.scene_id FROM agent_mission m LEFT JOIN agent_proposal p ON "
                    "m.proposal_id = 'p' || CAST(p.id AS TEXT) "
                    f"WHERE m.state IN ({marks}){recent} ORDER BY m.started_at, m.proposal_id"
                ),
                args,
            ).all()
        out: list[MissionBrief] = []
        for r in rows:
            try:
                body = json.loads(r[5])
            except ValueError:
                continue
            b = mission_brief(r[0], r[1], r[2], r[3], r[4], body, r[6])
            if (
                b is None
                or (kind is not None and b.kind != kind)
                or (scene_id is not None and b.scene_id != scene_id)
            ):
                continue
            out.append(b)
        return out

    def mission_of(self, proposal_id: str) -> MissionRecord | None:
        got = self._missions(*_where(proposal_id=proposal_id))
        return got[0] if got else None

    def _missions(self, where: str, args: dict[str, Any]) -> list[MissionRecord]:
        with mapped_db_errors("read missions"), self._rd() as conn:
            rows = conn.execute(
                text(
                    "SELECT proposal_id, mission_id, robot_id, adapter, worker, state, cause, history_json, "
                    f"body_json FROM agent_mission{where} ORDER BY started_at, proposal_id"
                ),
                args,
            ).all()
        return [
            MissionRecord(r[0], r[1], r[2], r[3], r[4], r[5], r[6], json.loads(r[8]), json.loads(r[7]))
            for r in rows
        ]

    # -- sessions -------------------------------------------------------------------------------
    def save_session(
        self, session_id: str, *, scene_id: str, owner: str | None, now: float, body: dict[str, Any]
    ) -> int:
        """Write the session; returns its new ``row_version``."""
        b = _json(body)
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
        """The durable event sequence in this database (``agent_event``); one per store, so that its
        ``watch`` callbacks hear of the events the state changes write."""
        if self._event_log is None:
            self._event_log = EventLog(self)
        return self._event_log
