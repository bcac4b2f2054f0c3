"""The agent state store's records (what ``AgentStateStore`` returns) and their row decoding."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ._event_log import EventDraft

MISSION_TERMINAL = frozenset({"arrived", "failed", "timed_out", "cancelled"})
MISSION_ACTIVE = ("accepted", "running")  # a mission not yet ended
PROPOSAL_STATES = ("pending", "accepted", "declined", "expired", "superseded")
_P_COLS = (
    "id, scene_id, session_id, state, message, scene_version, created_at, expires_at, updated_at, "
    "mission_id, row_version, body_json"
)


@dataclass(frozen=True)
class ProposalRecord:
    """A stored proposal: the columns and the body (the tools' ``Proposal`` JSON, status excluded)."""

    proposal_id: str
    scene_id: str
    session_id: str
    state: str
    message: str
    scene_version: int
    created_at: float
    expires_at: float
    updated_at: float
    mission_id: str | None
    row_version: int
    body: dict[str, Any]


@dataclass(frozen=True)
class OutboxRecord:
    outbox_id: int
    proposal_id: str
    robot_id: str
    state: str
    claimed_by: str | None
    mission_id: str | None
    error: str | None


@dataclass(frozen=True)
class MissionWrite:
    """A mission's state as a dispatcher records it (``AgentStateStore.record_mission``)."""

    proposal_id: str
    mission_id: str
    robot_id: str
    adapter: str
    worker: str
    state: str
    cause: str | None
    body: dict[str, Any]


@dataclass(frozen=True)
class MissionRecord(MissionWrite):
    """A stored mission: what was written last and its status history (``{t, state, cause}``)."""

    history: list[dict[str, Any]]


@dataclass(frozen=True)
class MissionBrief:
    """What a reader outside the tools needs of a stored mission that has not ended (``AgentStateStore.
    active_missions``): its keys, its kind (``navigate``, ``approach``, ``inspect``, ``reinspect``,
    ``patrol``), the object ids its waypoints target, and the scene of its proposal. The mapper holds a
    baseline of its map for each active reinspect mission (``mapper.semantics``, ``docs/semantics.md``)."""

    proposal_id: str
    mission_id: str
    robot_id: str
    state: str
    kind: str
    target_ids: tuple[int, ...]
    scene_id: str | None
    started_at: float

    @property
    def active(self) -> bool:
        return self.state in MISSION_ACTIVE


def mission_brief(
    proposal_id: str,
    mission_id: str,
    robot_id: str,
    state: str,
    started_at: float,
    body: Any,
    scene_id: str | None,
) -> MissionBrief | None:
    """The brief of a mission row whose body is the tools' ``MissionInfo`` JSON (``mission``: the kind;
    ``waypoints[i].target.resolved_id``: the targets); None when the body is not such an object (a reader
    skips it, it never fails on one)."""
    if not isinstance(body, dict) or not isinstance(body.get("mission"), str):
        return None
    targets: list[int] = []
    for w in body.get("waypoints") or ():
        t = w.get("target") if isinstance(w, dict) else None
        rid = t.get("resolved_id") if isinstance(t, dict) else None
        if isinstance(rid, int) and not isinstance(rid, bool) and rid not in targets:
            targets.append(rid)
    return MissionBrief(
        proposal_id, mission_id, robot_id, state, body["mission"], tuple(targets), scene_id, float(started_at)
    )


Emit = Callable[[ProposalRecord], EventDraft]  # a changed proposal -> the event that reports it


@dataclass(frozen=True)
class SessionRecord:
    session_id: str
    scene_id: str
    owner: str | None
    row_version: int
    body: dict[str, Any]


def proposal_key(proposal_id: str) -> int | None:
    """The row id behind ``p<N>``; None for anything else (an unknown id, never an error)."""
    if len(proposal_id) < 2 or proposal_id[0] != "p" or not proposal_id[1:].isdigit():
        return None
    n = int(proposal_id[1:])
    return n if 0 < n < 2**62 else None


def _proposal(row: Any) -> ProposalRecord:
    return ProposalRecord(
        proposal_id=f"p{row[0]}",
        scene_id=row[1],
        session_id=row[2],
        state=row[3],
        message=row[4],
        scene_version=int(row[5]),
        created_at=float(row[6]),
        expires_at=float(row[7]),
        updated_at=float(row[8]),
        mission_id=row[9],
        row_version=int(row[10]),
        body=json.loads(row[11]),
    )


def _outbox(row: Any) -> OutboxRecord:
    return OutboxRecord(int(row[0]), row[1], row[2], row[3], row[4], row[5], row[6])


_O_COLS = "id, proposal_id, robot_id, state, claimed_by, mission_id, error"
