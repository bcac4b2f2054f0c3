"""The agent state store's SQL pieces shared by its methods: the mission upsert (inside a caller's
transaction), the ``WHERE`` builder and the statement heads of the proposal and outbox moves."""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import Connection, text

from ._agent_records import MISSION_TERMINAL, MissionWrite


def _record_mission(conn: Connection, m: MissionWrite, now: float) -> bool:
    """Insert or update ``m`` in the caller's transaction; False when ignored (see ``record_mission``)."""
    entry = {"t": now, "state": m.state, "cause": m.cause}
    b = _json(m.body)
    args = {
        "p": m.proposal_id,
        "mi": m.mission_id,
        "r": m.robot_id,
        "a": m.adapter,
        "w": m.worker,
        "s": m.state,
        "c": m.cause,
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
        return True
    lock = " FOR UPDATE" if conn.dialect.name == "postgresql" else ""
    row = conn.execute(
        text(f"SELECT state, history_json FROM agent_mission WHERE proposal_id = :p{lock}"),
        {"p": m.proposal_id},
    ).one()
    if row[0] in MISSION_TERMINAL and m.state not in MISSION_TERMINAL:
        return False  # a late report of an earlier state never reopens an ended mission
    hist = json.loads(row[1])
    if row[0] != m.state:
        hist.append(entry)
    conn.execute(
        text(
            "UPDATE agent_mission SET state = :s, cause = :c, updated_at = :t, "
            "row_version = row_version + 1, history_json = :h, body_json = :b WHERE proposal_id = :p"
        ),
        {"s": m.state, "c": m.cause, "t": now, "h": json.dumps(hist), "b": b, "p": m.proposal_id},
    )
    return True


def _json(body: dict[str, Any]) -> str:
    return json.dumps(body, separators=(",", ":"))


def _where(**conds: str | None) -> tuple[str, dict[str, Any]]:
    """`` WHERE a = :a AND ...`` over the conditions that are not None, and their arguments."""
    args = {k: v for k, v in conds.items() if v is not None}
    return ((" WHERE " + " AND ".join(f"{k} = :{k}" for k in args)) if args else ""), args


_SET_STATE = (
    "UPDATE agent_proposal SET state = :to, message = :m, updated_at = :t, row_version = row_version + 1 "
)
_CLAIM = "UPDATE dispatch_outbox SET state = 'sending', claimed_by = :w, claimed_at = :t "
_FAIL = "UPDATE dispatch_outbox SET state = 'failed', finished_at = :t, error = :e "
