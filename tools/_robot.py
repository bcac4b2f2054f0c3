"""The robot gateway interface and its default: an in-process simulated planar robot.

The simulated robot follows the planned path of a released proposal (each waypoint's collision-free
via points, ``Waypoint.path``, then the waypoint): turn to face the next point (at most
``max_turn_rps``), drive (at most ``max_speed_mps``), and at a waypoint turn to its yaw. It never moves on its own: ``advance(dt)`` integrates ``dt`` seconds, so tests
step it and the server steps it from a timer. Faults can be injected for tests: ``fail`` (the next
mission fails after a second), ``stall`` (it stops moving and times out), ``crash`` (the gateway
disconnects; running missions fail; new ones raise ``RobotUnavailableError``).
"""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Callable
from typing import Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

from ._errors import RobotUnavailableError, UnknownMissionError
from ._results import MissionInfo, MissionState, Proposal, RobotState, Waypoint
from ._types import Pose2D

Fault = Literal["none", "fail", "stall", "crash"]
TERMINAL: frozenset[str] = frozenset({"arrived", "failed", "timed_out", "cancelled"})


class SimRobotConfig(BaseModel):
    """Limits of the simulated robot (the gate and the validators use the same numbers)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_speed_mps: float = Field(default=0.40, gt=0.0, le=0.40)
    max_turn_rps: float = Field(default=0.45, gt=0.0, le=0.45)
    position_tolerance_m: float = 0.02
    timeout_factor: float = Field(default=2.0, ge=1.0, description="deadline = factor * estimate + slack")
    timeout_slack_s: float = 10.0
    fail_after_s: float = 1.0


@runtime_checkable
class RobotGateway(Protocol):
    """What the tools need from a robot. A real robot bridge implements the same methods."""

    max_speed_mps: float
    max_turn_rps: float

    def state(self) -> RobotState: ...

    def pose(self) -> Pose2D | None: ...

    def set_pose(self, pose: Pose2D) -> None: ...

    def start(self, proposal: Proposal, now: float) -> MissionInfo:
        """Start executing an accepted proposal's waypoints; ``RobotUnavailableError`` when down."""
        ...

    def cancel(self, mission_id: str | None, now: float) -> list[str]:
        """Stop at once; returns the ids of the missions that were cancelled."""
        ...

    def missions(self) -> list[MissionInfo]: ...

    def mission(self, mission_id: str) -> MissionInfo: ...

    def advance(self, now: float) -> list[MissionInfo]:
        """Bring the robot up to time ``now``; returns the missions whose state changed."""
        ...

    def on_update(self, callback: Callable[[MissionInfo], None]) -> None: ...


def estimate_duration(start: Pose2D, waypoints: list[Waypoint], speed: float, turn: float) -> float:
    """Seconds to drive the waypoints at the given limits: through each planned via point (turn to
    face it, drive), then to the waypoint (turn, drive, turn to its yaw)."""
    total, cur = 0.0, start
    for wp in waypoints:
        for target in [*(Pose2D(x=v.x, y=v.y, yaw=0.0) for v in wp.path), wp.pose]:
            d = math.hypot(target.x - cur.x, target.y - cur.y)
            heading = math.atan2(target.y - cur.y, target.x - cur.x) if d > 1e-9 else cur.yaw
            total += abs(wrap_angle(heading - cur.yaw)) / turn + d / speed
            cur = Pose2D(x=target.x, y=target.y, yaw=heading)
        total += abs(wrap_angle(wp.pose.yaw - cur.yaw)) / turn
        cur = wp.pose
    return total


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


class _Run:
    def __init__(self, info: MissionInfo, deadline: float) -> None:
        self.info = info
        self.deadline = deadline
        self.phase: Literal["face", "drive", "align"] = "face"
        self.via = 0  # index into the current waypoint's planned path (== len: the waypoint itself)
        self.fail_at: float | None = None


class SimulatedRobot:
    """In-process planar robot: the default ``RobotGateway``."""

    def __init__(self, config: SimRobotConfig | None = None, pose: Pose2D | None = None) -> None:
        self.config = config or SimRobotConfig()
        self.max_speed_mps = self.config.max_speed_mps
        self.max_turn_rps = self.config.max_turn_rps
        self._pose = pose
        self._lock = threading.RLock()
        self._runs: dict[str, _Run] = {}
        self._order: list[str] = []
        self._active: str | None = None
        self._fault: Fault = "none"
        self._connected = True
        self._time: float | None = None
        self._ids = itertools.count(1)
        self._callbacks: list[Callable[[MissionInfo], None]] = []
        self.max_observed_speed = 0.0
        self.max_observed_turn = 0.0

    # -- test hooks ---------------------------------------------------------------------------
    def inject_fault(self, fault: Fault) -> None:
        """``fail``: the next mission fails; ``stall``: stop moving (times out); ``crash``: disconnect."""
        with self._lock:
            self._fault = fault
            if fault == "crash":
                self._connected = False
                changed = []
                for run in self._runs.values():
                    if run.info.status not in TERMINAL:
                        self._set(run, "failed", self._time or 0.0, "robot crashed: connection lost")
                        changed.append(run.info)
                self._active = None
            else:
                changed = []
        self._notify(changed)

    def recover(self) -> None:
        with self._lock:
            self._fault = "none"
            self._connected = True

    # -- gateway ------------------------------------------------------------------------------
    def on_update(self, callback: Callable[[MissionInfo], None]) -> None:
        self._callbacks.append(callback)

    def pose(self) -> Pose2D | None:
        return self._pose

    def set_pose(self, pose: Pose2D) -> None:
        with self._lock:
            self._pose = pose

    def state(self) -> RobotState:
        with self._lock:
            return RobotState(
                pose=self._pose,
                connected=self._connected,
                moving=self._active is not None and self._fault != "stall",
                mission_id=self._active,
                max_speed_mps=self.max_speed_mps,
                max_turn_rps=self.max_turn_rps,
            )

    def start(self, proposal: Proposal, now: float) -> MissionInfo:
        with self._lock:
            if not self._connected:
                raise RobotUnavailableError("the robot is not connected (crashed); nothing was sent")
            if self._pose is None:
                raise RobotUnavailableError("the robot's pose is unknown; nothing was sent")
            self._time = now if self._time is None else max(self._time, now)
            changed: list[MissionInfo] = []
            if self._active is not None:  # a new accepted goal replaces the running one
                run = self._runs[self._active]
                self._set(run, "cancelled", now, f"replaced by proposal {proposal.proposal_id}")
                changed.append(run.info)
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
            estimate = estimate_duration(
                self._pose, proposal.waypoints, self.max_speed_mps, self.max_turn_rps
            )
            run = _Run(info, now + self.config.timeout_factor * estimate + self.config.timeout_slack_s)
            if self._fault == "fail":
                run.fail_at = now + self.config.fail_after_s
                self._fault = "none"
            self._runs[mission_id] = run
            self._order.append(mission_id)
            self._active = mission_id
            changed.append(info)
        self._notify(changed)
        return info

    def cancel(self, mission_id: str | None, now: float) -> list[str]:
        with self._lock:
            if mission_id is not None and mission_id not in self._runs:
                raise UnknownMissionError(f"no mission {mission_id!r}", field="mission_id")
            ids = [mission_id] if mission_id is not None else list(self._runs)
            cancelled, changed = [], []
            for mid in ids:
                run = self._runs[mid]
                if run.info.status in TERMINAL:
                    continue
                self._set(run, "cancelled", now, "cancelled by request")
                cancelled.append(mid)
                changed.append(run.info)
                if self._active == mid:
                    self._active = None
        self._notify(changed)
        return cancelled

    def missions(self) -> list[MissionInfo]:
        with self._lock:
            return [self._runs[m].info for m in self._order]

    def mission(self, mission_id: str) -> MissionInfo:
        with self._lock:
            if mission_id not in self._runs:
                raise UnknownMissionError(f"no mission {mission_id!r}", field="mission_id")
            return self._runs[mission_id].info

    def prune(self, before: float) -> list[str]:
        """Forget finished missions last updated before ``before`` (retention); returns their ids."""
        with self._lock:
            old = [
                m
                for m in self._order
                if self._runs[m].info.status in TERMINAL and self._runs[m].info.updated_at < before
            ]
            for m in old:
                del self._runs[m]
            gone = set(old)
            self._order = [m for m in self._order if m not in gone]
        return old

    def advance(self, now: float) -> list[MissionInfo]:
        with self._lock:
            if self._time is None:
                self._time = now
                return []
            dt = now - self._time
            self._time = max(self._time, now)
            if dt <= 0 or self._active is None:
                return []
            run = self._runs[self._active]
            before = (run.info.status, run.info.waypoint_index)
            self._integrate(run, dt, now)
            changed = [run.info] if (run.info.status, run.info.waypoint_index) != before else []
        self._notify(changed)
        return changed

    # -- internals ----------------------------------------------------------------------------
    def _notify(self, infos: list[MissionInfo]) -> None:
        for info in infos:
            for cb in self._callbacks:
                cb(info)

    def _set(
        self, run: _Run, status: MissionState, now: float, message: str, index: int | None = None
    ) -> None:
        run.info = run.info.model_copy(
            update={
                "status": status,
                "updated_at": now,
                "message": message,
                "waypoint_index": run.info.waypoint_index if index is None else index,
            }
        )
        if status in TERMINAL and self._active == run.info.mission_id:
            self._active = None

    def _integrate(self, run: _Run, dt: float, now: float) -> None:
        start_t = now - dt
        if run.fail_at is not None and now >= run.fail_at:
            self._set(run, "failed", run.fail_at, "navigation failed: the planner found no path")
            return
        if self._fault == "stall":
            if now >= run.deadline:
                self._set(run, "timed_out", run.deadline, "timed out: the robot stopped making progress")
            return
        if run.info.status == "accepted":
            self._set(run, "running", start_t, "driving")
        budget = dt
        assert self._pose is not None
        tol = self.config.position_tolerance_m
        while budget > 1e-12 and run.info.status == "running":
            waypoint = run.info.waypoints[run.info.waypoint_index]
            on_path = run.via < len(waypoint.path)
            if on_path:  # a planned via point: face it and drive through it (no final turn)
                v = waypoint.path[run.via]
                wp = Pose2D(x=v.x, y=v.y, yaw=self._pose.yaw)
            else:
                wp = waypoint.pose
            p = self._pose
            dist = math.hypot(wp.x - p.x, wp.y - p.y)
            if run.phase == "face":
                if dist <= tol:
                    if on_path:
                        run.via += 1
                        continue
                    run.phase = "align"
                    continue
                budget = self._turn_towards(math.atan2(wp.y - p.y, wp.x - p.x), budget, now)
                if budget > 0:
                    run.phase = "drive"
            elif run.phase == "drive":
                step = min(dist, self.max_speed_mps * budget)
                used = step / self.max_speed_mps
                self.max_observed_speed = max(self.max_observed_speed, step / used if used > 0 else 0.0)
                if dist > 0:
                    self._pose = Pose2D(
                        x=p.x + (wp.x - p.x) * step / dist, y=p.y + (wp.y - p.y) * step / dist, yaw=p.yaw
                    )
                budget -= used
                if step >= dist - 1e-12:
                    self._pose = Pose2D(x=wp.x, y=wp.y, yaw=p.yaw)
                    if on_path:
                        run.via += 1
                        run.phase = "face"
                    else:
                        run.phase = "align"
            else:
                budget = self._turn_towards(wp.yaw, budget, now)
                if budget > 0 or abs(wrap_angle(wp.yaw - self._pose.yaw)) < 1e-9:
                    nxt = run.info.waypoint_index + 1
                    run.phase = "face"
                    run.via = 0
                    if nxt >= len(run.info.waypoints):
                        self._set(run, "arrived", now - budget, "arrived at the goal")
                    else:
                        self._set(run, "running", now - budget, f"reached waypoint {nxt}", index=nxt)
            if run.info.status == "running" and now >= run.deadline:
                self._set(run, "timed_out", run.deadline, "timed out before reaching the goal")

    def _turn_towards(self, target_yaw: float, budget: float, now: float) -> float:
        """Turn towards ``target_yaw`` within ``budget`` seconds; returns the unused seconds."""
        assert self._pose is not None
        p = self._pose
        delta = wrap_angle(target_yaw - p.yaw)
        need = abs(delta) / self.max_turn_rps
        if need <= budget:
            self._pose = Pose2D(x=p.x, y=p.y, yaw=wrap_angle(target_yaw))
            if need > 0:
                self.max_observed_turn = max(self.max_observed_turn, abs(delta) / need)
            return budget - need
        turned = math.copysign(self.max_turn_rps * budget, delta)
        self.max_observed_turn = max(self.max_observed_turn, abs(turned) / budget)
        self._pose = Pose2D(x=p.x, y=p.y, yaw=wrap_angle(p.yaw + turned))
        return 0.0
