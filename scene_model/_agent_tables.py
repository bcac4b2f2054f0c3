"""Storage rows of the agent's state: proposals, the dispatch outbox, missions, sessions (layout 5) and
the durable event log (layout 6).

Bodies are the wire models' JSON (the tools package owns their types); the columns that a
statement filters or moves (state, session, expiry, robot) are columns of their own. ``row_version``
counts the updates of a row, so a cache can tell a stale copy from the stored one.
"""

from __future__ import annotations

from sqlalchemy import BigInteger, Column, Index, Integer, Text, UniqueConstraint
from sqlmodel import Field, SQLModel


class ProposalRow(SQLModel, table=True):
    """One robot proposal; ``state`` moves only from ``pending`` (conditional updates)."""

    __tablename__ = "agent_proposal"
    __table_args__ = (
        Index("ix_agent_proposal_session", "session_id", "state"),
        Index("ix_agent_proposal_state", "state", "expires_at"),
    )

    id: int | None = Field(default=None, primary_key=True)
    scene_id: str = Field(max_length=200)
    session_id: str = Field(max_length=200)
    state: str = Field(max_length=16)
    message: str = Field(sa_column=Column(Text, nullable=False))
    scene_version: int = Field(sa_type=BigInteger, description="the map version it was validated at")
    created_at: float
    expires_at: float
    updated_at: float
    mission_id: str | None = Field(default=None, max_length=200)
    row_version: int = Field(default=1, sa_type=BigInteger)
    body_json: str = Field(sa_column=Column(Text, nullable=False))


class OutboxRow(SQLModel, table=True):
    """A release to the robot, written in the accepting transaction; one dispatcher sends it.

    ``state``: ``queued`` -> ``sending`` (claimed by one dispatcher) -> ``sent`` | ``failed``.
    """

    __tablename__ = "dispatch_outbox"
    __table_args__ = (
        UniqueConstraint("proposal_id", name="uq_outbox_proposal"),
        Index("ix_outbox_robot_state", "robot_id", "state"),
    )

    id: int | None = Field(default=None, primary_key=True)
    proposal_id: str = Field(max_length=64)
    robot_id: str = Field(max_length=200)
    state: str = Field(max_length=16)
    created_at: float
    claimed_by: str | None = Field(default=None, max_length=200)
    claimed_at: float | None = None
    finished_at: float | None = None
    mission_id: str | None = Field(default=None, max_length=200)
    error: str | None = Field(default=None, sa_column=Column(Text, nullable=True))


class MissionRow(SQLModel, table=True):
    """A released proposal's mission (one per proposal): latest status, history and outcome."""

    __tablename__ = "agent_mission"
    __table_args__ = (Index("ix_agent_mission_state", "robot_id", "state"),)

    proposal_id: str = Field(primary_key=True, max_length=64)
    mission_id: str = Field(max_length=200)
    robot_id: str = Field(max_length=200)
    adapter: str = Field(max_length=200)
    worker: str = Field(max_length=200, description="the dispatcher that sent it")
    state: str = Field(max_length=16)
    cause: str | None = Field(default=None, max_length=200)
    started_at: float
    updated_at: float
    row_version: int = Field(default=1, sa_type=BigInteger)
    history_json: str = Field(sa_column=Column(Text, nullable=False))
    body_json: str = Field(sa_column=Column(Text, nullable=False))


class SessionRow(SQLModel, table=True):
    """One operator session: owner principal, scene, operator pose, history and highlights (body)."""

    __tablename__ = "agent_session"

    session_id: str = Field(primary_key=True, max_length=200)
    scene_id: str = Field(max_length=200)
    owner: str | None = Field(default=None, max_length=200)
    updated_at: float
    row_version: int = Field(default=1, sa_type=BigInteger)
    body_json: str = Field(sa_column=Column(Text, nullable=False))


class EventRow(SQLModel, table=True):
    """One published event (``tools.Event``): ``seq`` is the global, monotonically increasing
    sequence of the store (``Last-Event-ID``); ``dedupe`` (unique when set) makes a publish that
    several workers make of the same fact (a new scene version) one row; ``size`` is the body's
    bytes (retention by bytes)."""

    __tablename__ = "agent_event"
    __table_args__ = (
        UniqueConstraint("dedupe", name="uq_agent_event_dedupe"),
        {"sqlite_autoincrement": True},
    )

    seq: int | None = Field(
        default=None,
        sa_column=Column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True, autoincrement=True),
    )
    type: str = Field(max_length=32)
    session_id: str | None = Field(default=None, max_length=200)
    timestamp: float
    dedupe: str | None = Field(default=None, max_length=200)
    size: int
    body_json: str = Field(sa_column=Column(Text, nullable=False))


AGENT_MODELS_V5 = (ProposalRow, OutboxRow, MissionRow, SessionRow)
AGENT_MODELS = (*AGENT_MODELS_V5, EventRow)
