"""The confirmation gate: robot-directed decisions become pending proposals; only an operator releases them.

``ConfirmationGate.propose`` turns a ``navigate_to`` tool call or a mission decision into a pending
``Proposal`` (id, exact goals, the scene version it was made at, an expiry) and never moves anything.
``accept`` re-validates the proposal against the *newest* Scene Model before one goal is sent:

* a target absorbed by a merge since the proposal is redirected to its survivor (causal resolution)
  and the goal is recomputed; the outcome tells the operator (``redirects``);
* a removed target, a split target, or a goal that is now inside an obstacle / outside the map is
  re-asked (a ``clarify`` outcome) and nothing is sent;
* an expired proposal is refused; a second acceptance is answered ``duplicate`` and sends nothing;
* only the ``operator`` role accepts or declines.

Safety margins (standoff default, robot radius, bounds margin) come from ``GateConfig``, not from the
decision. The bookkeeping is a ``ProposalBook`` (thread-safe, in memory by default) and motion goes
through a ``RobotExecutor``; both are protocols so that the tools' robot backend plugs in.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Sequence
from enum import StrEnum
from typing import Any, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field

from scene_model import (
    MemoryKind,
    ResolveMode,
    ResolveStatus,
    SceneModel,
    SceneObject,
    SceneStoreAPI,
    Vec3,
)

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    MissionDecision,
    RefuseDecision,
    ToolCallDecision,
)
from ._errors import RouterInputError, UnknownProposalError
from ._geometry import GeometryConfig, approach_goal, point_problem

Role = Literal["operator", "observer", "agent"]


class GateConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    ttl_s: float = Field(default=60.0, gt=0.0, description="a proposal expires this long after it is made")
    geometry: GeometryConfig = GeometryConfig()


class NavigationGoal(BaseModel):
    """One exact floor goal the robot will be sent, and what it is for."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    point: Vec3 = Field(description="floor point, map frame, metres")
    yaw: float | None = Field(default=None, description="heading at arrival (faces the target), radians")
    target_id: int | None = Field(default=None, description="the object this goal approaches")
    standoff_m: float | None = None
    place: str | None = None


class ProposalStatus(StrEnum):
    PENDING = "pending"
    ACCEPTING = "accepting"  # claimed by one acceptance; no second one gets past this
    EXECUTED = "executed"
    DECLINED = "declined"
    EXPIRED = "expired"
    REASKED = "reasked"  # re-validation failed at acceptance: the operator was asked again
    FAILED = "failed"  # the robot backend refused the goal


class Proposal(BaseModel):
    """A staged robot action: nothing moves until an operator accepts it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str
    session_id: str = "default"
    scene_id: str = "default"
    action: Literal["navigate_to", "start_mission"]
    mission: Literal["approach", "inspect", "reinspect", "patrol"] | None = None
    target_ids: tuple[int, ...] = ()
    point: Vec3 | None = None
    place: str | None = None
    standoff_m: float
    goals: tuple[NavigationGoal, ...] = Field(min_length=1)
    scene_version: int = Field(ge=1, description="the Scene Model version the goals were computed on")
    created_at: float
    expires_at: float
    summary: str = Field(description="what the operator is asked to confirm")

    def tool_arguments(self) -> tuple[str, dict[str, Any]]:
        """The robot tool and arguments this proposal executes as."""
        if self.action == "start_mission":
            return "start_mission", {"mission": self.mission, "target_ids": list(self.target_ids)}
        if self.target_ids:
            return "navigate_to", {"object_id": self.target_ids[0], "standoff_m": self.standoff_m}
        if self.place is not None:
            return "navigate_to", {"place": self.place, "standoff_m": self.standoff_m}
        return "navigate_to", {"point": list(self.goals[0].point), "standoff_m": self.standoff_m}


class Redirect(BaseModel):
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
    """What happened to one propose / accept / decline."""

    model_config = ConfigDict(frozen=True)

    status: GateStatus
    proposal_id: str | None = None
    proposal: Proposal | None = Field(default=None, description="the proposal (re-validated on execute)")
    goals_sent: tuple[NavigationGoal, ...] = ()
    redirects: tuple[Redirect, ...] = ()
    clarify: ClarifyDecision | None = None
    refuse: RefuseDecision | None = None
    effect: dict[str, Any] | None = Field(default=None, description="the robot backend's answer")
    message: str = Field(description="short text for the operator")


class RobotExecutor(Protocol):
    """The robot backend: sends one accepted proposal's goals. Only the gate calls it."""

    def execute(self, proposal: Proposal) -> dict[str, Any]: ...


class ProposalBook(Protocol):
    """Proposal bookkeeping: storage and atomic status transitions."""

    def add(self, proposal: Proposal) -> None: ...

    def get(self, proposal_id: str) -> tuple[Proposal, ProposalStatus] | None: ...

    def transition(self, proposal_id: str, expected: ProposalStatus, new: ProposalStatus) -> bool:
        """Set ``new`` iff the status is ``expected`` (atomically); False otherwise."""
        ...

    def pending(self, session_id: str | None = None) -> Sequence[Proposal]: ...


class InMemoryProposalBook:
    """A thread-safe ``ProposalBook`` in process memory."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: dict[str, tuple[Proposal, ProposalStatus]] = {}

    def add(self, proposal: Proposal) -> None:
        with self._lock:
            if proposal.id in self._items:
                raise RouterInputError(f"proposal {proposal.id} already exists", field="id")
            self._items[proposal.id] = (proposal, ProposalStatus.PENDING)

    def get(self, proposal_id: str) -> tuple[Proposal, ProposalStatus] | None:
        with self._lock:
            return self._items.get(proposal_id)

    def transition(self, proposal_id: str, expected: ProposalStatus, new: ProposalStatus) -> bool:
        with self._lock:
            item = self._items.get(proposal_id)
            if item is None or item[1] is not expected:
                return False
            self._items[proposal_id] = (item[0], new)
            return True

    def pending(self, session_id: str | None = None) -> list[Proposal]:
        with self._lock:
            return [
                p
                for p, s in self._items.values()
                if s is ProposalStatus.PENDING and (session_id is None or p.session_id == session_id)
            ]


class _Rejected(Exception):
    """Internal: goal computation failed with a decision to hand back."""

    def __init__(self, decision: ClarifyDecision | RefuseDecision) -> None:
        self.decision = decision
        super().__init__(getattr(decision, "question", None) or getattr(decision, "reason", ""))


def _fmt(p: Vec3) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f})"


class ConfirmationGate:
    """Stages robot-directed decisions and releases them only on an operator's acceptance."""

    def __init__(
        self,
        store: SceneStoreAPI,
        robot: RobotExecutor,
        *,
        book: ProposalBook | None = None,
        config: GateConfig | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.store = store
        self.robot = robot
        self.book: ProposalBook = book if book is not None else InMemoryProposalBook()
        self.config = config if config is not None else GateConfig()
        self._clock = clock
        self._ids = itertools.count(1)
        self._id_lock = threading.Lock()

    # -- staging -----------------------------------------------------------------------------
    def propose(
        self,
        decision: Decision,
        *,
        session_id: str = "default",
        scene_id: str = "default",
        now: float | None = None,
    ) -> GateOutcome:
        """Stage a robot-directed decision; returns ``proposed`` or a ``refused`` / ``reask`` outcome."""
        now = self._clock() if now is None else now
        scene = self.store.latest(scene_id)
        try:
            action, mission, targets, point, place, standoff = self._unpack(decision)
            goals = self._goals(scene, targets, point, place, standoff, session_id)
        except _Rejected as rej:
            return self._rejected_outcome(None, rej.decision)
        with self._id_lock:
            pid = f"p{next(self._ids)}-{int(now * 1000) % 100000:05d}"
        proposal = Proposal(
            id=pid,
            session_id=session_id,
            scene_id=scene_id,
            action=action,
            mission=mission,
            target_ids=tuple(targets),
            point=point,
            place=place,
            standoff_m=standoff,
            goals=tuple(goals),
            scene_version=scene.version,
            created_at=now,
            expires_at=now + self.config.ttl_s,
            summary=self._summary(action, mission, targets, goals, scene),
        )
        self.book.add(proposal)
        return GateOutcome(
            status=GateStatus.PROPOSED,
            proposal_id=pid,
            proposal=proposal,
            message=f"{proposal.summary} Confirm?",
        )

    def pending(self, session_id: str | None = None) -> Sequence[Proposal]:
        return self.book.pending(session_id)

    def newest_pending(self, session_id: str | None = None) -> Proposal | None:
        items = self.book.pending(session_id)
        return max(items, key=lambda p: p.created_at) if items else None

    # -- release -----------------------------------------------------------------------------
    def accept(self, proposal_id: str, *, role: str, now: float | None = None) -> GateOutcome:
        """Release the proposal after re-validating it on the newest Scene Model (operator only)."""
        now = self._clock() if now is None else now
        proposal, status = self._get(proposal_id)
        if role != "operator":
            return self._refused(proposal, "not_operator", "Only the operator can confirm robot motion.")
        if status is not ProposalStatus.PENDING:
            return self._not_pending(proposal, status)
        if now > proposal.expires_at:
            self.book.transition(proposal.id, ProposalStatus.PENDING, ProposalStatus.EXPIRED)
            return self._refused(proposal, "expired", "That proposal expired; please ask again.")
        if not self.book.transition(proposal.id, ProposalStatus.PENDING, ProposalStatus.ACCEPTING):
            got = self.book.get(proposal.id)
            return self._not_pending(proposal, got[1] if got else ProposalStatus.EXPIRED)
        try:
            final, redirects = self._revalidate(proposal)
        except _Rejected as rej:
            self.book.transition(proposal.id, ProposalStatus.ACCEPTING, ProposalStatus.REASKED)
            return self._rejected_outcome(proposal, rej.decision)
        effect = self.robot.execute(final)
        self.book.transition(proposal.id, ProposalStatus.ACCEPTING, ProposalStatus.EXECUTED)
        msg = "Sent: " + final.summary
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
            proposal_id=proposal.id,
            proposal=final,
            goals_sent=final.goals,
            redirects=tuple(redirects),
            effect=effect,
            message=msg,
        )

    def decline(self, proposal_id: str, *, role: str, now: float | None = None) -> GateOutcome:
        """Drop the proposal (operator only); nothing is sent."""
        proposal, status = self._get(proposal_id)
        if role != "operator":
            return self._refused(proposal, "not_operator", "Only the operator can decline robot motion.")
        if not self.book.transition(proposal.id, ProposalStatus.PENDING, ProposalStatus.DECLINED):
            return self._not_pending(proposal, status)
        return GateOutcome(
            status=GateStatus.DECLINED, proposal_id=proposal.id, proposal=proposal, message="Cancelled."
        )

    # -- internals ---------------------------------------------------------------------------
    def _get(self, proposal_id: str) -> tuple[Proposal, ProposalStatus]:
        got = self.book.get(proposal_id)
        if got is None:
            raise UnknownProposalError(f"no proposal with id {proposal_id!r}", field="proposal_id")
        return got

    def _not_pending(self, proposal: Proposal, status: ProposalStatus) -> GateOutcome:
        if status in (ProposalStatus.EXECUTED, ProposalStatus.ACCEPTING):
            return GateOutcome(
                status=GateStatus.DUPLICATE,
                proposal_id=proposal.id,
                proposal=proposal,
                message="Already confirmed; the goal was sent once.",
            )
        return self._refused(proposal, str(status), f"That proposal is {status.value}; nothing was sent.")

    def _refused(self, proposal: Proposal | None, policy: str, reason: str) -> GateOutcome:
        return GateOutcome(
            status=GateStatus.REFUSED,
            proposal_id=proposal.id if proposal else None,
            proposal=proposal,
            refuse=RefuseDecision(reason=reason, policy=policy),
            message=reason,
        )

    def _rejected_outcome(
        self, proposal: Proposal | None, decision: ClarifyDecision | RefuseDecision
    ) -> GateOutcome:
        if isinstance(decision, ClarifyDecision):
            return GateOutcome(
                status=GateStatus.REASK,
                proposal_id=proposal.id if proposal else None,
                proposal=proposal,
                clarify=decision,
                message=decision.question,
            )
        return self._refused(proposal, decision.policy, decision.reason)

    def _unpack(
        self, decision: Decision
    ) -> tuple[
        Literal["navigate_to", "start_mission"],
        Literal["approach", "inspect", "reinspect", "patrol"] | None,
        list[int],
        Vec3 | None,
        str | None,
        float,
    ]:
        geo = self.config.geometry
        if isinstance(decision, MissionDecision):
            if not decision.arguments.target_ids:
                raise _Rejected(
                    RefuseDecision(reason=f"A {decision.name} mission needs a target.", policy="no_target")
                )
            return (
                "start_mission",
                decision.name,
                list(decision.arguments.target_ids),
                None,
                None,
                (geo.default_standoff_m),
            )
        if isinstance(decision, ToolCallDecision) and decision.name == "start_mission":
            args = decision.arguments
            mission = args.get("mission")
            if mission not in ("approach", "inspect", "reinspect", "patrol"):
                raise _Rejected(
                    ClarifyDecision(
                        question="Which mission: approach, inspect, reinspect or patrol?",
                        reason=ClarifyReason.MISSING_ARGUMENT,
                    )
                )
            return self._unpack(
                MissionDecision(name=mission, arguments={"target_ids": list(args.get("target_ids") or [])})  # type: ignore[arg-type]
            )
        if isinstance(decision, ToolCallDecision) and decision.name == "navigate_to":
            a = decision.arguments
            standoff = a.get("standoff_m")
            standoff_f = geo.default_standoff_m if standoff is None else float(standoff)
            if not 0.0 <= standoff_f <= geo.max_standoff_m or not math.isfinite(standoff_f):
                raise _Rejected(
                    RefuseDecision(
                        reason=f"A standoff of {standoff_f} m is outside 0..{geo.max_standoff_m} m.",
                        policy="bounds",
                    )
                )
            given = [k for k in ("object_id", "point", "place") if a.get(k) is not None]
            if not given:
                raise _Rejected(
                    RefuseDecision(reason="I need a target to move the robot to.", policy="no_target")
                )
            if len(given) > 1:
                raise _Rejected(
                    ClarifyDecision(
                        question="Should the robot go to the object, the point or the place?",
                        reason=ClarifyReason.INVALID_ARGUMENTS,
                    )
                )
            if a.get("object_id") is not None:
                return "navigate_to", None, [int(a["object_id"])], None, None, standoff_f
            if a.get("point") is not None:
                pt = tuple(float(c) for c in a["point"])
                if len(pt) != 3:
                    raise _Rejected(
                        ClarifyDecision(
                            question="Which point should the robot go to?",
                            reason=ClarifyReason.INVALID_ARGUMENTS,
                        )
                    )
                return "navigate_to", None, [], (pt[0], pt[1], pt[2]), None, standoff_f
            return "navigate_to", None, [], None, str(a["place"]), standoff_f
        raise RouterInputError(f"decision {decision.kind!r} is not robot-directed", field="decision")

    def _place_point(self, place: str, session_id: str) -> Vec3 | None:
        want = place.strip().lower()
        for rec in self.store.recall(text=None):
            if rec.kind is MemoryKind.PLACE and rec.name and rec.name.strip().lower() == want:
                if rec.point is not None:
                    return rec.point
        return None

    def _goals(
        self,
        scene: SceneModel,
        targets: Sequence[int],
        point: Vec3 | None,
        place: str | None,
        standoff: float,
        session_id: str,
    ) -> list[NavigationGoal]:
        geo = self.config.geometry
        robot_xy = scene.robot.position if scene.robot else None
        goals: list[NavigationGoal] = []
        if targets:
            prev = robot_xy
            for tid in targets:
                obj = scene.object(tid)
                if obj is None or obj.status.value != "active":
                    raise _Rejected(
                        ClarifyDecision(
                            question=f"Object {tid} is not in the current map. Which object do you mean?",
                            reason=ClarifyReason.STALE_TARGET if obj else ClarifyReason.UNKNOWN_TARGET,
                        )
                    )
                got = approach_goal(scene, obj, standoff, geo, toward=prev)
                if got is None:
                    raise _Rejected(
                        ClarifyDecision(
                            question=f"There is no free spot {standoff:.1f} m from {obj.label} {obj.id}. "
                            "Pick another goal?",
                            reason=ClarifyReason.INVALID_GOAL,
                            candidates=[obj.id],
                        )
                    )
                p, yaw = got
                goals.append(NavigationGoal(point=p, yaw=yaw, target_id=obj.id, standoff_m=standoff))
                prev = p
            return goals
        if place is not None:
            pp = self._place_point(place, session_id)
            if pp is None:
                raise _Rejected(
                    ClarifyDecision(
                        question=f"I don't know a place called {place!r}. Where is it?",
                        reason=ClarifyReason.UNKNOWN_TARGET,
                    )
                )
            point = pp
        assert point is not None
        floor_pt: Vec3 = (point[0], point[1], scene.bounds.floor_z)
        problem = point_problem(scene, floor_pt, geo)
        if problem == "outside_map":
            raise _Rejected(
                RefuseDecision(reason=f"The goal {_fmt(floor_pt)} is outside the map.", policy="outside_map")
            )
        if problem is not None:
            oid = int(problem.split(":", 1)[1])
            raise _Rejected(
                RefuseDecision(
                    reason=f"The goal {_fmt(floor_pt)} is inside object {oid}.", policy="inside_obstacle"
                )
            )
        return [NavigationGoal(point=floor_pt, place=place)]

    def _revalidate(self, proposal: Proposal) -> tuple[Proposal, list[Redirect]]:
        """Re-check ``proposal`` on the newest Scene Model; redirect merged targets, reject the rest."""
        latest = self.store.latest(proposal.scene_id)
        redirects: list[Redirect] = []
        targets: list[int] = []
        for tid in proposal.target_ids:
            res = self.store.resolve(
                tid, proposal.scene_version, ResolveMode.CAUSAL, scene_id=proposal.scene_id
            )
            if res.status is ResolveStatus.RESOLVED and res.resolved_id is not None:
                if res.resolved_id != tid:
                    redirects.append(Redirect(from_id=tid, to_id=res.resolved_id, chain=res.chain))
                targets.append(res.resolved_id)
                continue
            if res.status is ResolveStatus.AMBIGUOUS:
                raise _Rejected(
                    ClarifyDecision(
                        question=f"Object {tid} was split into {', '.join(map(str, res.candidates))}. "
                        "Which one?",
                        reason=ClarifyReason.STALE_TARGET,
                        candidates=list(res.candidates),
                    )
                )
            raise _Rejected(
                ClarifyDecision(
                    question=f"Object {tid} is no longer in the map ({res.reason or res.status.value}). "
                    "Where should the robot go instead?",
                    reason=ClarifyReason.STALE_TARGET,
                )
            )
        # de-duplicate targets that merged into the same survivor, keeping order
        targets = list(dict.fromkeys(targets))
        unchanged = latest.version == proposal.scene_version and not redirects
        if unchanged:
            return proposal, []
        try:
            goals = self._goals(
                latest, targets, proposal.point, proposal.place, proposal.standoff_m, proposal.session_id
            )
        except _Rejected as rej:
            d = rej.decision
            if isinstance(d, RefuseDecision):
                d = ClarifyDecision(
                    question=d.reason + " The map changed since you asked; where should the robot go?",
                    reason=ClarifyReason.INVALID_GOAL,
                )
            raise _Rejected(d) from None
        final = proposal.model_copy(
            update={
                "target_ids": tuple(targets),
                "goals": tuple(goals),
                "scene_version": latest.version,
                "summary": self._summary(proposal.action, proposal.mission, targets, goals, latest),
            }
        )
        return final, redirects

    @staticmethod
    def _summary(
        action: str,
        mission: str | None,
        targets: Sequence[int],
        goals: Sequence[NavigationGoal],
        scene: SceneModel,
    ) -> str:
        def name(tid: int) -> str:
            obj: SceneObject | None = scene.object(tid)
            return f"{obj.label} {tid}" if obj else f"object {tid}"

        if action == "start_mission":
            return f"{mission} mission over {', '.join(name(t) for t in targets)}."
        g = goals[0]
        if g.target_id is not None:
            return f"Go to {name(g.target_id)} (goal {_fmt(g.point)}, {g.standoff_m:.1f} m standoff)."
        if g.place is not None:
            return f"Go to {g.place} at {_fmt(g.point)}."
        return f"Go to the floor point {_fmt(g.point)}."
