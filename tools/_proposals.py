"""Pending robot proposals, kept in the store (``scene_model.AgentStateStore``): the bookkeeping
that the confirmation gate (router/gate.py) drives.

Transitions: pending -> accepted | declined | expired | superseded. Only ``pending`` moves, through
a conditional update in the database, so several server processes sharing one store agree: of two
acceptances of one proposal, wherever they run, exactly one succeeds. Accepting also queues the
release (the outbox row) in the same transaction; ``tools._dispatch`` sends it once.

Every change is announced with a ``proposal`` event. With ``in_tx`` (the server: the event bus is the
store's own event log) the event row is written in the transaction of the change it reports, so a
crash between the two cannot lose it; otherwise (one process, the in-memory bus) ``on_change``
publishes it after the commit.
"""

from __future__ import annotations

import builtins
from collections.abc import Callable

from scene_model import AgentStateStore, EventDraft, ProposalRecord

from ._errors import ProposalStateError, UnknownProposalError
from ._results import Proposal, ProposalStatus, Waypoint
from ._types import ResolvedRef

_MOVES: dict[ProposalStatus, frozenset[ProposalStatus]] = {
    "pending": frozenset({"accepted", "declined", "expired", "superseded"}),
    "accepted": frozenset(),
    "declined": frozenset(),
    "expired": frozenset(),
    "superseded": frozenset(),
}
_COLUMNS = ("proposal_id", "session_id", "status", "message", "mission_id", "created_at", "expires_at")
EXPIRED_MESSAGE = "expired before it was accepted"


def _to_proposal(r: ProposalRecord) -> Proposal:
    return Proposal.model_validate(
        {
            **r.body,
            "proposal_id": r.proposal_id,
            "session_id": r.session_id,
            "status": r.state,
            "message": r.message,
            "mission_id": r.mission_id,
            "scene_version": r.scene_version,
            "created_at": r.created_at,
            "expires_at": r.expires_at,
        }
    )


def _body(p: Proposal) -> dict[str, object]:
    return p.model_dump(mode="json", exclude=set(_COLUMNS) | {"scene_version"})


class ProposalBook:
    """Proposals by id, read from and written to the agent state store (thread- and process-safe)."""

    def __init__(
        self,
        state: AgentStateStore,
        now: Callable[[], float],
        ttl_s: float,
        on_change: Callable[[Proposal], None],
        *,
        scene_id: str = "default",
        robot_id: str = "robot",
        in_tx: bool = False,
    ) -> None:
        self.state = state
        self._now = now
        self.ttl_s = ttl_s
        self._on_change = on_change
        self.scene_id = scene_id
        self.robot_id = robot_id
        self.emit: Callable[[ProposalRecord], EventDraft] | None = self._draft if in_tx else None

    def _draft(self, r: ProposalRecord) -> EventDraft:
        """The ``proposal`` event of a changed row, written in the change's transaction."""
        p = _to_proposal(r)
        return EventDraft("proposal", p.model_dump(mode="json"), p.session_id, self._now())

    def _changed(self, recs: builtins.list[ProposalRecord]) -> builtins.list[Proposal]:
        """The changed proposals; announced here unless their events went with the change."""
        out = [_to_proposal(r) for r in recs]
        if self.emit is None:
            for p in out:
                self._on_change(p)
        return out

    def create(
        self,
        *,
        session_id: str,
        tool: str,
        arguments: dict[str, object],
        mission: str,
        targets: builtins.list[ResolvedRef],
        waypoints: builtins.list[Waypoint],
        scene_version: int,
        message: str = "",
    ) -> tuple[Proposal, builtins.list[str]]:
        """A new pending proposal; older pending proposals of the same session become superseded."""
        now = self._now()
        draft = Proposal.model_validate(
            {
                "proposal_id": "p0",
                "session_id": session_id,
                "tool": tool,
                "arguments": arguments,
                "mission": mission,
                "targets": targets,
                "waypoints": waypoints,
                "scene_version": scene_version,
                "created_at": now,
                "expires_at": now + self.ttl_s,
                "status": "pending",
                "message": message,
            }
        )
        rec, sup = self.state.create_proposal(
            scene_id=self.scene_id,
            session_id=session_id,
            scene_version=scene_version,
            created_at=now,
            expires_at=now + self.ttl_s,
            message=message,
            body=_body(draft),
            emit=self.emit,
        )
        *changed, proposal = self._changed([*sup, rec])
        return proposal, [p.proposal_id for p in changed]

    def _read(self, proposal_id: str) -> Proposal:
        rec = self.state.get_proposal(proposal_id)
        if rec is None:
            raise UnknownProposalError(f"no proposal {proposal_id!r}", field="proposal_id")
        return _to_proposal(rec)

    def get(self, proposal_id: str) -> Proposal:
        """The proposal (a pending one past its expiry is marked expired first)."""
        p = self._read(proposal_id)
        if p.status == "pending" and self._now() >= p.expires_at:
            self.expire_due()
            p = self._read(proposal_id)
        return p

    def list(
        self, session_id: str | None = None, status: ProposalStatus | None = None
    ) -> builtins.list[Proposal]:
        """Proposals (oldest first); pending ones past their expiry are marked expired first."""
        now = self._now()
        if status in (None, "pending"):
            due = [r for r in self.state.list_proposals(session_id, "pending") if now >= r.expires_at]
            if due:
                self.expire_due()
        return [_to_proposal(r) for r in self.state.list_proposals(session_id, status)]

    def mark(self, proposal_id: str, status: ProposalStatus, message: str = "") -> Proposal:
        """Move a pending proposal to ``status``; anything else raises ``ProposalStateError``.

        Accepting is one transaction that also queues the release for the robot's dispatcher; a
        proposal whose expiry has passed is marked expired and the acceptance raises.
        """
        p = self.get(proposal_id)
        if status not in _MOVES[p.status]:
            raise ProposalStateError(
                f"proposal {proposal_id} is {p.status}; it cannot become {status}", field="proposal_id"
            )
        now = self._now()
        msg = message or p.message
        if status == "accepted":
            rec = self.state.accept_proposal(proposal_id, msg, now, self.robot_id, emit=self.emit)
        else:
            rec = self.state.move_proposal(proposal_id, status, msg, now, emit=self.emit)
        if rec is None:  # moved by another writer (or it expired) since it was read
            self.expire_due()
            got = self._read(proposal_id)
            if status == "accepted" and got.status == "expired":
                raise ProposalStateError(
                    f"proposal {proposal_id} expired at t={got.expires_at:.1f}; nothing was sent"
                )
            raise ProposalStateError(
                f"proposal {proposal_id} is {got.status}; it cannot become {status}", field="proposal_id"
            )
        return self._changed([rec])[0]

    def update(self, proposal_id: str, **fields: object) -> Proposal:
        """Replace fields of a pending proposal (the gate's re-validation: redirected targets, new
        waypoints); a proposal that is no longer pending is returned unchanged."""
        p = self._read(proposal_id)
        out = Proposal.model_validate({**p.model_dump(), **fields})
        rec = self.state.update_pending_body(
            proposal_id, _body(out), out.scene_version, self._now(), emit=self.emit
        )
        if rec is None:
            return self._read(proposal_id)
        return self._changed([rec])[0]

    def released(self, rec: ProposalRecord) -> Proposal:
        """A proposal whose release the dispatcher just recorded (announced, unless its event went
        with the release's transaction)."""
        return self._changed([rec])[0]

    def expire_due(self) -> builtins.list[Proposal]:
        now = self._now()
        due = self.state.next_expiry()  # a read: the timer calls this every tick, writers stay free
        if due is None or now < due:
            return []
        return self._changed(self.state.expire_due(now, EXPIRED_MESSAGE, emit=self.emit))

    def prune(self, before: float) -> builtins.list[str]:
        """Forget finished (not pending) proposals created before ``before``; returns their ids.

        A released proposal's mission keeps its proposal id; the robot's own retention drops it."""
        return self.state.prune_proposals(before)

    def find(
        self, session_id: str | None = None, status: ProposalStatus | None = None
    ) -> builtins.list[Proposal]:
        """Alias of ``list``."""
        return self.list(session_id, status)
