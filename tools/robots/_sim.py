"""``SimAdapter``: the in-process simulated robot as a ``RobotAdapter`` (host time, stepped by
``tick``). It follows the host's via points with the shared drive model and can be told to fail:
``abort`` (the next goal aborts after ``fail_after_s``), ``stall`` (it stops moving), ``reject``
(the next goal is rejected), ``die`` (it goes silent: ``connected()`` turns false)."""

from __future__ import annotations

import math
import time
from typing import Literal

from .._robot import SimRobotConfig
from .._types import Pose2D
from ._book import GoalBook
from ._drive import DriveModel
from ._gateway import AdapterGateway, GatewayConfig
from ._protocol import TERMINAL_STATES, CancelResult, FramedPose, GoalState, NavGoal, SubmitResult

SimFault = Literal["none", "abort", "stall", "reject", "die"]


class SimAdapter(GoalBook):
    name = "sim"

    def __init__(
        self,
        pose: Pose2D | None = None,
        *,
        fail_after_s: float = 1.0,
        time_scale: float = 1.0,
        max_speed_mps: float = 0.40,
        max_turn_rps: float = 0.45,
    ) -> None:
        super().__init__()
        self._limits = (max_speed_mps, max_turn_rps)
        self._drive: DriveModel | None = None
        if pose is not None:
            self.set_pose(pose)
        self._goal: NavGoal | None = None
        self._fault: SimFault = "none"
        self._alive = True
        self._now: float | None = None
        self._abort_at: float | None = None
        self.fail_after_s = fail_after_s
        self.time_scale = time_scale  # the simulated robot runs this much faster than host time

    # -- test hooks -----------------------------------------------------------------------------
    def inject_fault(self, fault: SimFault) -> None:
        with self._lock:
            self._fault = fault
            if fault == "die":
                self._alive = False

    def set_pose(self, pose: Pose2D) -> None:
        with self._lock:
            self._drive = DriveModel(pose.x, pose.y, pose.yaw, *self._limits)

    @property
    def drive(self) -> DriveModel | None:
        return self._drive

    # -- RobotAdapter ---------------------------------------------------------------------------
    def start(self) -> None:
        return None

    def close(self) -> None:
        with self._lock:
            self._alive = False

    def connected(self) -> bool:
        return self._alive

    def pose(self) -> FramedPose | None:
        with self._lock:
            d = self._drive
            if d is None:
                return None
            return FramedPose(x=d.x, y=d.y, yaw=d.yaw, stamp=time.monotonic())

    def submit(self, goal: NavGoal) -> SubmitResult:
        with self._lock:
            self._stats.submitted += 1
            if not self._alive:
                return SubmitResult(goal_id=goal.goal_id, accepted=False, reason="not connected")
            if self._fault == "reject" or self._drive is None:
                self._fault = "none"
                self._stats.rejected += 1
                self._push(goal.goal_id, GoalState.REJECTED, "the robot rejected the goal")
                return SubmitResult(goal_id=goal.goal_id, accepted=False, reason="rejected by the simulator")
            if self._goal is not None and self._states.get(self._goal.goal_id) not in TERMINAL_STATES:
                self._push(self._goal.goal_id, GoalState.CANCELED, "preempted by a new goal")
            self._goal = goal
            self._drive.follow([*goal.path, (goal.x, goal.y)], goal.yaw)
            self._push(goal.goal_id, GoalState.ACCEPTED, "accepted")
            if self._fault == "abort":
                self._abort_at = (self._now or 0.0) + self.fail_after_s / self.time_scale
                self._fault = "none"
            return SubmitResult(goal_id=goal.goal_id, accepted=True)

    def cancel(self, goal_id: str) -> CancelResult:
        with self._lock:
            noop = self._cancel_noop(goal_id, goal_id in self._states, "goal")
            if noop is not None:
                return noop
            if self._drive is not None:
                self._drive.stop()
            self._push(goal_id, GoalState.CANCELED, "cancelled")
            return CancelResult(goal_id=goal_id, outcome="canceled")

    def tick(self, now: float) -> None:
        with self._lock:
            prev = self._now
            self._now = now if prev is None else max(prev, now)
            if prev is None or not self._alive or self._goal is None or self._drive is None:
                return
            gid = self._goal.goal_id
            if self._states.get(gid) in TERMINAL_STATES:
                return
            dt = (now - prev) * self.time_scale
            if dt <= 0:
                return
            if self._states.get(gid) is GoalState.ACCEPTED:
                self._push(gid, GoalState.EXECUTING, "driving")
            if self._abort_at is not None and now >= self._abort_at:
                self._abort_at = None
                self._drive.stop()
                self._push(gid, GoalState.ABORTED, "navigation failed: the controller gave up")
                return
            if self._fault == "stall":
                return
            if self._drive.step(dt):
                d = math.hypot(self._drive.x - self._goal.x, self._drive.y - self._goal.y)
                self._push(gid, GoalState.SUCCEEDED, f"arrived ({d:.3f} m from the goal)")


def sim_gateway(
    config: SimRobotConfig | None = None, pose: Pose2D | None = None, *, time_scale: float = 1.0
) -> AdapterGateway:
    """The default robot: ``AdapterGateway(SimAdapter(...))`` with ``config``'s limits and deadlines
    (what ``ToolContext`` uses when it is given no robot, and ``cogreal serve --robot sim``)."""
    c = config or SimRobotConfig()
    adapter = SimAdapter(
        pose,
        fail_after_s=c.fail_after_s,
        time_scale=time_scale,
        max_speed_mps=c.max_speed_mps,
        max_turn_rps=c.max_turn_rps,
    )
    return AdapterGateway(
        adapter,
        GatewayConfig(
            max_speed_mps=c.max_speed_mps,
            max_turn_rps=c.max_turn_rps,
            tolerance_m=c.position_tolerance_m,
            timeout_factor=c.timeout_factor,
            timeout_slack_s=c.timeout_slack_s,
            time_scale=time_scale,
        ),
    )
