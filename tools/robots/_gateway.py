"""``AdapterGateway``: the host side of the gateway protocol, as the ``tools.RobotGateway`` the tools
and the confirmation gate drive.

A released proposal becomes a mission; each of its waypoints becomes one ``NavGoal`` (with the
host's planned via points), submitted when the previous one succeeded. Updates from the adapter move
the mission (executing -> running, the last goal's success -> arrived). The host keeps its own
deadline per goal (``timeout_factor`` x the drive estimate + ``timeout_slack_s``, capped by the
goal's ``timeout_s``): past it the goal is cancelled on the robot and the mission times out. A robot
that goes silent fails its running mission with ``connection_lost`` and is sent nothing new
(``RobotUnavailableError``). A proposal is dispatched at most once (a second ``start`` for the same
proposal returns the first mission and is counted in ``duplicate_dispatch_refused``). Nothing is
retried silently: every outcome carries a ``cause`` that says whose it was.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict, Field

from .._errors import RobotUnavailableError, UnknownMissionError
from .._results import MissionInfo, MissionState, Proposal, RobotState, Waypoint
from .._robot import estimate_duration
from .._types import Pose2D
from ._protocol import TERMINAL_STATES, GoalState, GoalUpdate, NavGoal, RobotAdapter

TERMINAL_MISSION: frozenset[str] = frozenset({"arrived", "failed", "timed_out", "cancelled"})
#: who a failed / timed-out mission's outcome is attributed to
ROBOT_CAUSES = frozenset({"aborted", "rejected", "timeout", "connection_lost"})


class GatewayConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    max_speed_mps: float = Field(default=0.40, gt=0.0, le=0.40)
    max_turn_rps: float = Field(default=0.45, gt=0.0, le=0.45)
    tolerance_m: float = Field(default=0.10, gt=0.0, le=1.0)
    timeout_factor: float = Field(default=2.0, ge=1.0, le=20.0)
    timeout_slack_s: float = Field(default=10.0, ge=0.0, le=600.0)
    frame_id: str = "map"
    time_scale: float = Field(
        default=1.0, gt=0.0, le=100.0, description="the robot runs this much faster than real time"
    )


@dataclass
class _Mission:
    info: MissionInfo
    goal_ids: list[str] = field(default_factory=list)
    deadline: float = math.inf
    submitted_at: float = 0.0
    acked_at: float | None = None


class AdapterGateway:
    """A ``tools.RobotGateway`` over any ``RobotAdapter``."""

    def __init__(self, adapter: RobotAdapter, config: GatewayConfig | None = None) -> None:
        self.adapter = adapter
        self.config = config or GatewayConfig()
        self.max_speed_mps = self.config.max_speed_mps
        self.max_turn_rps = self.config.max_turn_rps
        self._lock = threading.RLock()
        self._missions: dict[str, _Mission] = {}
        self._order: list[str] = []
        self._by_goal: dict[str, str] = {}
        self._by_proposal: dict[str, str] = {}
        self._active: str | None = None
        self._ids = itertools.count(1)
        self._callbacks: list[Callable[[MissionInfo], None]] = []
        self._fallback_pose: Pose2D | None = None
        self.duplicate_dispatch_refused = 0
        self.goals_sent = 0
        self.ack_latencies_s: list[float] = []

    # -- RobotGateway ---------------------------------------------------------------------------
    def on_update(self, callback: Callable[[MissionInfo], None]) -> None:
        self._callbacks.append(callback)

    def pose(self) -> Pose2D | None:
        p = self.adapter.pose()
        if p is None:
            return self._fallback_pose
        return Pose2D(x=p.x, y=p.y, yaw=p.yaw)

    def set_pose(self, pose: Pose2D) -> None:
        """Only a robot that reports no pose takes one from the host (the simulator's start)."""
        setter = getattr(self.adapter, "set_pose", None)
        if callable(setter):
            setter(pose)

    def state(self) -> RobotState:
        with self._lock:
            active = self._active
        return RobotState(
            pose=self.pose(),
            connected=self.adapter.connected(),
            moving=active is not None,
            mission_id=active,
            max_speed_mps=self.max_speed_mps,
            max_turn_rps=self.max_turn_rps,
        )

    def start(self, proposal: Proposal, now: float) -> MissionInfo:
        self.adapter.tick(now)  # a host-stepped robot (the simulator) starts the goal at ``now``
        changed: list[MissionInfo] = []
        with self._lock:
            if proposal.proposal_id in self._by_proposal:
                self.duplicate_dispatch_refused += 1
                mid = self._by_proposal[proposal.proposal_id]
                if mid not in self._missions:  # dispatched long ago and pruned: still never twice
                    raise RobotUnavailableError(
                        f"proposal {proposal.proposal_id} was already dispatched (mission {mid}); nothing was sent"
                    )
                return self._missions[mid].info
            if not self.adapter.connected():
                raise RobotUnavailableError(
                    f"the robot ({self.adapter.name}) is not connected; nothing was sent"
                )
            start = self.pose()
            if start is None:
                raise RobotUnavailableError("the robot's pose is unknown; nothing was sent")
            if self._active is not None:
                changed += self._cancel_locked(
                    self._active, now, f"replaced by proposal {proposal.proposal_id}"
                )
            mission_id = f"m{next(self._ids)}"
            info = MissionInfo(
                mission_id=mission_id,
                proposal_id=proposal.proposal_id,
                mission=proposal.mission,
                status="accepted",
                waypoint_index=0,
                waypoints=proposal.waypoints,
                started_at=now,
                updated_at=now,
                message="accepted",
            )
            m = _Mission(info=info)
            self._missions[mission_id] = m
            self._order.append(mission_id)
            self._by_proposal[proposal.proposal_id] = mission_id
            self._active = mission_id
            changed += self._submit_leg(m, 0, start, now)
            changed.append(m.info)
        self._notify(changed)
        return self._missions[mission_id].info

    def cancel(self, mission_id: str | None, now: float) -> list[str]:
        changed: list[MissionInfo] = []
        with self._lock:
            if mission_id is not None and mission_id not in self._missions:
                raise UnknownMissionError(f"no mission {mission_id!r}", field="mission_id")
            ids = [mission_id] if mission_id is not None else list(self._missions)
            out = []
            for mid in ids:
                if self._missions[mid].info.status in TERMINAL_MISSION:
                    continue  # cancel of a finished mission: a typed no-op (not listed)
                changed += self._cancel_locked(mid, now, "cancelled by request")
                out.append(mid)
        self._notify(changed)
        return out

    def missions(self) -> list[MissionInfo]:
        with self._lock:
            return [self._missions[m].info for m in self._order]

    def mission(self, mission_id: str) -> MissionInfo:
        with self._lock:
            if mission_id not in self._missions:
                raise UnknownMissionError(f"no mission {mission_id!r}", field="mission_id")
            return self._missions[mission_id].info

    def prune(self, before: float) -> list[str]:
        """Forget finished missions last updated before ``before`` (the server's retention); the
        record that their proposals were dispatched is kept."""
        with self._lock:
            gone = [
                mid
                for mid in self._order
                if self._missions[mid].info.status in TERMINAL_MISSION
                and self._missions[mid].info.updated_at < before
            ]
            for mid in gone:
                m = self._missions.pop(mid)
                for gid in m.goal_ids:
                    self._by_goal.pop(gid, None)
            self._order = [m for m in self._order if m not in gone]
            return gone

    def advance(self, now: float) -> list[MissionInfo]:
        self.adapter.tick(now)
        changed: list[MissionInfo] = []
        with self._lock:
            for u in self.adapter.drain():
                changed += self._apply(u, now)
            if self._active is not None:
                m = self._missions[self._active]
                if not self.adapter.connected():
                    changed += self._finish(
                        m, "failed", now, "connection_lost", "the robot stopped answering"
                    )
                elif now >= m.deadline:
                    gid = m.goal_ids[-1]
                    self.adapter.cancel(gid)
                    changed += self._finish(
                        m,
                        "timed_out",
                        now,
                        "timeout",
                        f"no arrival by the host deadline (goal {gid} cancelled)",
                    )
        self._notify(changed)
        return changed

    # -- internals ------------------------------------------------------------------------------
    def _goal(self, m: _Mission, k: int, wp: Waypoint, start: Pose2D) -> NavGoal:
        est = estimate_duration(start, [wp], self.max_speed_mps, self.max_turn_rps) / self.config.time_scale
        timeout = (
            self.config.timeout_factor * est + self.config.timeout_slack_s
        )  # slack: not scaled (latency is real time)
        return NavGoal(
            goal_id=f"{m.info.mission_id}-{k}-{next(self._ids)}",
            frame_id=self.config.frame_id,
            x=wp.pose.x,
            y=wp.pose.y,
            yaw=wp.pose.yaw,
            tolerance_m=self.config.tolerance_m,
            timeout_s=max(1.0, timeout),
            path=tuple((p.x, p.y) for p in wp.path),
        )

    def _submit_leg(self, m: _Mission, k: int, start: Pose2D, now: float) -> list[MissionInfo]:
        goal = self._goal(m, k, m.info.waypoints[k], start)
        m.goal_ids.append(goal.goal_id)
        self._by_goal[goal.goal_id] = m.info.mission_id
        m.deadline = now + goal.timeout_s
        m.submitted_at = time.monotonic()
        m.acked_at = None
        res = self.adapter.submit(goal)
        self.goals_sent += 1
        if not res.accepted:
            return self._finish(
                m, "failed", now, "rejected", f"the robot rejected goal {goal.goal_id}: {res.reason}"
            )
        return []

    def _apply(self, u: GoalUpdate, now: float) -> list[MissionInfo]:
        mid = self._by_goal.get(u.goal_id)
        if mid is None:
            return []  # the adapter counted it (unknown goal id)
        m = self._missions[mid]
        if m.info.status in TERMINAL_MISSION or u.goal_id != m.goal_ids[-1]:
            return []  # a late update for a goal this mission is done with
        if m.acked_at is None and u.state is not GoalState.REJECTED:
            m.acked_at = u.stamp
            self.ack_latencies_s.append(max(0.0, u.stamp - m.submitted_at))
        if u.state in (GoalState.ACCEPTED, GoalState.EXECUTING, GoalState.CANCELING):
            if m.info.status == "accepted" and u.state is GoalState.EXECUTING:
                return self._set(m, "running", now, "driving")
            return []
        if u.state is GoalState.SUCCEEDED:
            k = m.info.waypoint_index + 1
            if k >= len(m.info.waypoints):
                return self._finish(m, "arrived", now, None, "arrived at the goal")
            out = self._set(m, "running", now, f"reached waypoint {k}", index=k)
            start = m.info.waypoints[k - 1].pose
            return out + self._submit_leg(m, k, start, now)
        if u.state is GoalState.CANCELED:
            return self._finish(m, "cancelled", now, "canceled", u.message or "cancelled by the robot")
        cause = {
            GoalState.ABORTED: "aborted",
            GoalState.REJECTED: "rejected",
            GoalState.TIMEOUT: "timeout",
            GoalState.CONNECTION_LOST: "connection_lost",
        }[u.state]
        status: MissionState = "timed_out" if u.state is GoalState.TIMEOUT else "failed"
        assert u.state in TERMINAL_STATES
        return self._finish(m, status, now, cause, u.message or f"the robot reported {u.state.value}")

    def _cancel_locked(self, mid: str, now: float, why: str) -> list[MissionInfo]:
        m = self._missions[mid]
        if m.goal_ids:
            self.adapter.cancel(m.goal_ids[-1])
        return self._finish(m, "cancelled", now, "cancelled", why)

    def _finish(
        self, m: _Mission, status: MissionState, now: float, cause: str | None, message: str
    ) -> list[MissionInfo]:
        if m.info.status in TERMINAL_MISSION:
            return []
        whose = "" if cause is None else (" [robot]" if cause in ROBOT_CAUSES else " [host]")
        out = self._set(m, status, now, f"{message}{whose}", cause=cause)
        if self._active == m.info.mission_id:
            self._active = None
        return out

    def _set(
        self,
        m: _Mission,
        status: MissionState,
        now: float,
        message: str,
        index: int | None = None,
        cause: str | None = None,
    ) -> list[MissionInfo]:
        upd: dict[str, object] = {"status": status, "updated_at": now, "message": message}
        if index is not None:
            upd["waypoint_index"] = index
        if cause is not None:
            upd["cause"] = cause
        m.info = m.info.model_copy(update=upd)
        return [m.info]

    def _notify(self, infos: list[MissionInfo]) -> None:
        for info in infos:
            for cb in self._callbacks:
                cb(info)
