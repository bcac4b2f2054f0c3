"""``Agent``: route one request and carry out its effect through the tools and the gate.

Read and session tools run at once; ``navigate_to`` and missions become pending proposals (the gate);
a ``confirm`` accepts or declines the pending proposal (operator only); ``cancel_mission`` acts at
once; ``clarify`` / ``refuse`` / ``no_call`` only reply. Push-to-talk and ``cogreal ask`` use this.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny

from tools import Proposal, ResultModel, ToolContext, ToolError, ToolRuntimeError, run_validated

from ._decisions import (
    ClarifyDecision,
    ConfirmDecision,
    Decision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
    is_robot_directed,
)
from ._gate import ConfirmationGate, GateOutcome, GateStatus, decision_tool_call
from ._inputs import HistoryTurn, RouteResult, RouterInput
from ._router import Router


class AgentResult(BaseModel):
    """What one request did: the decision, its effect or pending proposal, a reply, per-stage latency."""

    model_config = ConfigDict(frozen=True)

    decision: Decision
    route: RouteResult
    effect: SerializeAsAny[ResultModel] | None = Field(
        default=None, description="the tool's typed result (read / session tools)"
    )
    error: dict[str, Any] | None = Field(default=None, description="a tool's typed refusal, if it refused")
    proposal: Proposal | None = Field(default=None, description="the pending (or released) proposal")
    gate: GateOutcome | None = None
    reply: str = Field(description="short text to show or speak")
    latency_ms: dict[str, float] = Field(
        default_factory=dict, description="asr, route, validate, execute, total"
    )


SALIENT_IDS = 5  # object ids of a result remembered for the next turn's "it" / "them"


class Agent:
    """Router + tools + gate, with a per-session dialogue history."""

    def __init__(
        self, router: Router, ctx: ToolContext, gate: ConfirmationGate | None = None, history: int = 16
    ) -> None:
        self.router = router
        self.ctx = ctx
        self.gate = gate if gate is not None else ConfirmationGate(ctx)
        self._history: dict[str, deque[HistoryTurn]] = {}
        self._shown: dict[str, str] = {}  # session -> the proposal id its operator was last shown
        self._lock = threading.Lock()
        self._max = history

    def forget_session(self, session_id: str) -> None:
        """Drop a session's dialogue history and last-shown proposal (the server's session retention)."""
        with self._lock:
            self._history.pop(session_id, None)
            self._shown.pop(session_id, None)

    def shown(self, session_id: str) -> str | None:
        """The proposal this session's operator was last shown (the only one a bare "yes" releases)."""
        with self._lock:
            return self._shown.get(session_id)

    def _show(self, session_id: str, proposal: Proposal | None) -> None:
        if proposal is not None and proposal.status == "pending":
            with self._lock:
                self._shown[session_id] = proposal.proposal_id

    def _confirmable(self, session_id: str, pid: str | None) -> tuple[Proposal | None, str | None]:
        """(the proposal a spoken yes / no may answer, or None with the reply that says why not).

        Only a pending proposal of this very session, and only the one its operator was last shown:
        a proposal staged elsewhere, or slipped into the session after the operator's last look, is
        shown (and so becomes the one a next "yes" answers) instead of released."""
        newest = self.gate.newest_pending(session_id)
        p: Proposal | None = None
        if pid:
            try:
                p = self.ctx.proposals.get(pid)
            except ToolError:
                p = None
            if p is None or p.session_id != session_id:
                p = newest
        else:
            p = newest
        if p is None:
            return None, "There is nothing waiting for confirmation in this session."
        if p.status == "pending" and p.proposal_id != self.shown(session_id):
            self._show(session_id, p)
            return None, (
                f"Proposal {p.proposal_id} is waiting, and you have not been shown it yet: "
                f"{self.gate.summary(p)} Say yes again to confirm it."
            )
        return p, None

    def history(self, session_id: str) -> tuple[HistoryTurn, ...]:
        with self._lock:
            return tuple(self._history.get(session_id, ()))

    def _remember_turn(self, session_id: str, turn: HistoryTurn) -> None:
        with self._lock:
            self._history.setdefault(session_id, deque(maxlen=self._max)).append(turn)

    def handle(
        self,
        inp: RouterInput,
        *,
        asr_ms: float | None = None,
        authorize: Callable[[str], None] | None = None,
    ) -> AgentResult:
        """Route ``inp`` and carry out its effect. ``authorize(tool_name)`` runs before any tool is
        called or any proposal is staged (the server's role check: it raises to refuse, and then
        nothing is staged, written, cancelled or remembered)."""
        t0 = time.perf_counter()
        if not inp.history:
            inp = inp.model_copy(update={"history": self.history(inp.session_id)})
        routed = self.router.route(inp)
        t1 = time.perf_counter()
        d = routed.decision
        effect: ResultModel | None = None
        error: dict[str, Any] | None = None
        proposal: Proposal | None = None
        outcome: GateOutcome | None = None
        ids: list[int] = []
        if authorize is not None:
            if is_robot_directed(d):
                authorize(decision_tool_call(d)[0])
            elif isinstance(d, ToolCallDecision):
                authorize(d.name)
        if isinstance(d, ConfirmDecision):
            target, why = self._confirmable(inp.session_id, d.proposal_id)
            if target is None:
                proposal = self.gate.newest_pending(inp.session_id)
                reply = why or ""
            else:
                pid = target.proposal_id
                outcome = (
                    self.gate.accept(pid, role=inp.role)
                    if d.accept
                    else self.gate.decline(pid, role=inp.role)
                )
                proposal = outcome.proposal
                reply = f"{pid}: {outcome.message}"
        elif is_robot_directed(d):
            outcome = self.gate.propose(d, session_id=inp.session_id)
            proposal, reply = outcome.proposal, outcome.message
            self._show(inp.session_id, proposal)
            if outcome.status is GateStatus.PROPOSED and proposal is not None:
                ids = [t.resolved_id for t in proposal.targets]
        elif isinstance(d, ToolCallDecision):
            extra: dict[str, Any] = {}
            if d.name == "answer_visual_question" and inp.image is not None and "image" not in d.arguments:
                extra["image"] = inp.image
            try:
                typed = d.typed_arguments(**extra)  # the tool is known: typed error naming the field
                result = run_validated(self.ctx, d.name, typed, session_id=inp.session_id)
            except ToolError as exc:
                error = exc.to_payload()
                reply = f"I couldn't do that: {exc.reason}"
            except ToolRuntimeError as exc:
                error = exc.to_payload()
                reply = f"That failed: {exc}"
            else:
                effect = result
                ids = result.named_ids()[:SALIENT_IDS]
                reply = result.summary()
        elif isinstance(d, ClarifyDecision):
            reply = d.question
        elif isinstance(d, RefuseDecision):
            reply = d.reason
        elif isinstance(d, NoCallDecision):
            reply = d.reply
        else:  # pragma: no cover - the union is closed
            reply = ""
        t2 = time.perf_counter()
        self._remember_turn(
            inp.session_id,
            HistoryTurn(
                utterance=inp.utterance,
                decision=d,
                object_ids=tuple(ids),
                proposal_id=proposal.proposal_id if proposal is not None else None,
                scene_version=routed.scene_version,
            ),
        )
        lat = {
            "asr": asr_ms if asr_ms is not None else 0.0,
            "route": routed.latency_ms.get("pre", 0.0) + routed.latency_ms.get("route", 0.0),
            "validate": routed.latency_ms.get("validate", 0.0),
            "execute": (t2 - t1) * 1000,
        }
        lat["total"] = lat["asr"] + (t2 - t0) * 1000
        return AgentResult(
            decision=d,
            route=routed,
            effect=effect,
            error=error,
            proposal=proposal,
            gate=outcome,
            reply=reply,
            latency_ms=lat,
        )
