"""The confirmation gate: robot-directed decisions become pending proposals; only an operator releases them.

``ConfirmationGate.propose`` runs a ``navigate_to`` / ``start_mission`` decision through the tools,
which only *stage* a pending proposal (exact waypoints, the scene version, an expiry) in
``ToolContext.proposals``; nothing moves. ``accept`` then, in this order:

1. refuses a non-operator role (the proposal stays pending) and an expired proposal;
2. answers ``duplicate`` for a proposal that was already accepted (one goal is ever sent);
3. re-validates the proposal against the *newest* Scene Model (``tools.revalidate_proposal``):
   a target absorbed by a merge is redirected to its survivor (causal resolution) and the waypoints
   are recomputed, and the outcome tells the operator; a removed or split target, or a goal now inside
   an obstacle / outside the map, is re-asked (a ``clarify`` outcome) and the proposal is declined;
   a goal the planner can no longer reach on the newest map (``NoPathError``) is refused (policy
   ``no_path``) and declined: the re-planned path, never the staged one, is what the robot drives;
   a map that is no longer localized (``NotLocalizedError``) is refused (policy ``not_localized``,
   the reason names the scene version and the localization state) and declined;
4. marks it accepted (atomically: a concurrent second acceptance gets ``duplicate``) and releases it
   once with ``ToolContext.execute_proposal``.

No other path in the router starts motion.
"""

from __future__ import annotations

import threading
from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from tools import (
    MissionInfo,
    NoFreeGoalError,
    NoPathError,
    NotLocalizedError,
    OutOfBoundsError,
    Proposal,
    ProposalResult,
    ProposalStateError,
    ToolContext,
    ToolError,
    UnknownObjectIdError,
    UnknownPlaceError,
    UnresolvableObjectError,
    execute,
    revalidate_proposal,
)

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    MissionDecision,
    RefuseDecision,
    ToolCallDecision,
)
from ._errors import RouterInputError


class Redirect(BaseModel):
    """A target the gate redirected through the merge lineage at acceptance."""

    model_config = ConfigDict(frozen=True)

    from_id: int
    to_id: int
    chain: tuple[int, ...] = ()


class GateStatus(StrEnum):
    PROPOSED = "proposed"
    EXECUTED = "executed"
    DECLINED = "declined"
    REASK = "reask"
    REFUSED = "refused"
    DUPLICATE = "duplicate"


class GateOutcome(BaseModel):
    """What one propose / accept / decline did."""

    model_config = ConfigDict(frozen=True)

    status: GateStatus
    proposal_id: str | None = None
    proposal: Proposal | None = Field(default=None, description="the proposal (re-validated when executed)")
    mission: MissionInfo | None = Field(default=None, description="the released mission (executed only)")
    redirects: tuple[Redirect, ...] = ()
    clarify: ClarifyDecision | None = None
    refuse: RefuseDecision | None = None
    message: str = Field(description="short text for the operator")

    @property
    def goals_sent(self) -> int:
        return len(self.mission.waypoints) if self.mission is not None else 0


def decision_tool_call(decision: Decision) -> tuple[str, dict[str, Any]]:
    """The robot tool call a robot-directed decision stands for."""
    if isinstance(decision, MissionDecision):
        return "start_mission", {"mission": decision.name, "target_ids": list(decision.arguments.target_ids)}
    if isinstance(decision, ToolCallDecision) and decision.name in ("navigate_to", "start_mission"):
        return decision.name, dict(decision.arguments)
    raise RouterInputError(f"decision {decision.kind!r} is not robot-directed", field="decision")


def tool_error_decision(exc: ToolError) -> ClarifyDecision | RefuseDecision:
    """Map a tool's refusal of a robot goal to what the operator is told."""
    if isinstance(exc, NoPathError):
        return RefuseDecision(reason=f"I can't send the robot there: {exc.reason}.", policy="no_path")
    if isinstance(exc, NotLocalizedError):
        return RefuseDecision(
            reason=f"I can't send the robot anywhere: {exc.reason}.", policy="not_localized"
        )
    if isinstance(exc, OutOfBoundsError):
        policy = "inside_obstacle" if "inside" in exc.reason else "outside_map"
        return RefuseDecision(reason=f"I can't send the robot there: {exc.reason}.", policy=policy)
    if isinstance(exc, UnresolvableObjectError):
        cands = [int(c) for c in getattr(exc, "candidates", ()) or ()]
        return ClarifyDecision(question=f"{exc.reason}.", reason=ClarifyReason.STALE_TARGET, candidates=cands)
    if isinstance(exc, UnknownObjectIdError | UnknownPlaceError):
        return ClarifyDecision(
            question=f"{exc.reason}. Which one do you mean?", reason=ClarifyReason.UNKNOWN_TARGET
        )
    if isinstance(exc, NoFreeGoalError):
        return ClarifyDecision(
            question=f"{exc.reason}. Pick another goal?", reason=ClarifyReason.INVALID_GOAL
        )
    return ClarifyDecision(question=f"{exc}", reason=ClarifyReason.INVALID_ARGUMENTS)


class ConfirmationGate:
    """Stages robot-directed decisions and releases them only on an operator's acceptance."""

    def __init__(self, ctx: ToolContext, *, revalidate: bool = True) -> None:
        """``revalidate=False`` releases a proposal as it was staged, without step 3: an ablation for
        the benchmark (``cogreal bench agent --no-revalidate``), never for a deployed gate."""
        self.ctx = ctx
        self.revalidate = revalidate
        self._accept_lock = threading.Lock()

    # -- staging -----------------------------------------------------------------------------
    def propose(self, decision: Decision, *, session_id: str = "default") -> GateOutcome:
        """Stage a robot-directed decision; ``proposed``, or ``refused`` / ``reask`` when the tools refuse."""
        name, args = decision_tool_call(decision)
        try:
            result = execute(self.ctx, name, args, session_id=session_id)
        except ToolError as exc:
            d = tool_error_decision(exc)
            if isinstance(d, RefuseDecision):
                return GateOutcome(status=GateStatus.REFUSED, refuse=d, message=d.reason)
            return GateOutcome(status=GateStatus.REASK, clarify=d, message=d.question)
        assert isinstance(result, ProposalResult)
        p = result.proposal
        merged = [t for t in p.targets if t.via_merge]
        return GateOutcome(
            status=GateStatus.PROPOSED,
            proposal_id=p.proposal_id,
            proposal=p,
            redirects=tuple(
                Redirect(from_id=t.requested_id, to_id=t.resolved_id, chain=tuple(t.chain)) for t in merged
            ),
            message=f"{_summary(p)} Confirm? (proposal {p.proposal_id})",
        )

    @staticmethod
    def summary(p: Proposal) -> str:
        """One line: where the proposal sends the robot."""
        return _summary(p)

    def pending(self, session_id: str | None = None) -> list[Proposal]:
        return self.ctx.proposals.list(session_id=session_id, status="pending")

    def newest_pending(self, session_id: str | None = None) -> Proposal | None:
        items = self.pending(session_id)
        return max(items, key=lambda p: p.created_at) if items else None

    # -- release -----------------------------------------------------------------------------
    def accept(self, proposal_id: str, *, role: str, now: float | None = None) -> GateOutcome:
        """Release the proposal after re-validating it on the newest Scene Model (operator only).

        ``now`` (the tools' clock when None) is checked against the proposal's expiry.
        """
        p = self._get(proposal_id)
        if role != "operator":
            return self._refused(p, "not_operator", "Only the operator can confirm robot motion.")
        with self._accept_lock:
            p = self._get(proposal_id)
            if p.status == "accepted":
                return GateOutcome(
                    status=GateStatus.DUPLICATE,
                    proposal_id=p.proposal_id,
                    proposal=p,
                    mission=self._mission_of(p),
                    message="Already confirmed; the goal was sent once.",
                )
            t = self.ctx.clock.now() if now is None else now
            if p.status == "pending" and t >= p.expires_at:
                p = self.ctx.proposals.mark(p.proposal_id, "expired", "expired before it was accepted")
            if p.status != "pending":
                why = (
                    "That proposal expired; please ask again."
                    if p.status == "expired"
                    else (f"That proposal was {p.status}; nothing was sent.")
                )
                return self._refused(p, p.status, why)
            try:
                updated = revalidate_proposal(self.ctx, p.proposal_id)[0] if self.revalidate else p
            except ToolError as exc:
                d = tool_error_decision(exc)
                if isinstance(exc, NoPathError | NotLocalizedError):  # refuse, send nothing
                    self.ctx.proposals.mark(p.proposal_id, "declined", f"refused at acceptance: {exc.reason}")
                    assert isinstance(d, RefuseDecision)
                    why = "The map changed" if isinstance(exc, NoPathError) else "Localization was lost"
                    return GateOutcome(
                        status=GateStatus.REFUSED,
                        proposal_id=p.proposal_id,
                        proposal=p,
                        refuse=d,
                        message=f"{d.reason} {why} since you asked; nothing was sent.",
                    )
                if isinstance(d, RefuseDecision):
                    d = ClarifyDecision(
                        question=f"{d.reason} The map changed since you asked; where should the robot go?",
                        reason=ClarifyReason.INVALID_GOAL,
                    )
                self.ctx.proposals.mark(p.proposal_id, "declined", f"re-asked at acceptance: {exc.reason}")
                return GateOutcome(
                    status=GateStatus.REASK,
                    proposal_id=p.proposal_id,
                    proposal=p,
                    clarify=d,
                    message=d.question,
                )
            redirects = tuple(
                Redirect(from_id=old.resolved_id, to_id=new.resolved_id, chain=tuple(new.chain))
                for old, new in zip(p.targets, updated.targets, strict=True)
                if old.resolved_id != new.resolved_id
            )
            try:
                accepted = self.ctx.proposals.mark(p.proposal_id, "accepted", "accepted by the operator")
            except ProposalStateError:
                got = self._get(proposal_id)
                if got.status == "accepted":
                    return GateOutcome(
                        status=GateStatus.DUPLICATE,
                        proposal_id=got.proposal_id,
                        proposal=got,
                        message="Already confirmed; the goal was sent once.",
                    )
                return self._refused(got, got.status, f"That proposal is {got.status}; nothing was sent.")
            mission = self.ctx.execute_proposal(accepted.proposal_id)
            final = self._get(proposal_id)
        msg = "Sent: " + _summary(final)
        if redirects:
            msg = (
                "; ".join(
                    f"object {r.from_id} was merged into {r.to_id}, going to {r.to_id} instead"
                    for r in redirects
                )
                + ". "
                + msg
            )
        return GateOutcome(
            status=GateStatus.EXECUTED,
            proposal_id=final.proposal_id,
            proposal=final,
            mission=mission,
            redirects=redirects,
            message=msg,
        )

    def decline(self, proposal_id: str, *, role: str) -> GateOutcome:
        """Drop the proposal (operator only); nothing is sent."""
        p = self._get(proposal_id)
        if role != "operator":
            return self._refused(p, "not_operator", "Only the operator can decline robot motion.")
        try:
            out = self.ctx.proposals.mark(p.proposal_id, "declined", "declined by the operator")
        except ProposalStateError:
            got = self._get(proposal_id)
            return self._refused(got, got.status, f"That proposal is {got.status}; nothing to decline.")
        return GateOutcome(
            status=GateStatus.DECLINED, proposal_id=out.proposal_id, proposal=out, message="Cancelled."
        )

    # -- internals ---------------------------------------------------------------------------
    def _get(self, proposal_id: str) -> Proposal:
        return self.ctx.proposals.get(proposal_id)  # tools.UnknownProposalError names proposal_id

    def _mission_of(self, p: Proposal) -> MissionInfo | None:
        return self.ctx.mission_of(p)

    @staticmethod
    def _refused(p: Proposal | None, policy: str, reason: str) -> GateOutcome:
        return GateOutcome(
            status=GateStatus.REFUSED,
            proposal_id=p.proposal_id if p else None,
            proposal=p,
            refuse=RefuseDecision(reason=reason, policy=policy),
            message=reason,
        )


def _summary(p: Proposal) -> str:
    wp = p.waypoints
    if p.mission == "navigate":
        g = wp[0].pose
        what = wp[0].note or "goal"
        return f"Go to ({g.x:.2f}, {g.y:.2f}) [{what}]."
    ids = ", ".join(str(t.resolved_id) for t in p.targets)
    return f"{p.mission} mission over {ids} ({len(wp)} waypoints)."
