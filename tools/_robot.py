"""The robot gateway interface (``RobotGateway``: what the tools and the confirmation gate need from a
robot), the limits of the default simulated robot, and the drive-time estimate the host's deadlines use.

Every robot is one adapter of the gateway protocol behind ``tools.robots.AdapterGateway``; the
server's default is the in-process simulator (``tools.robots.SimAdapter``, built by
``tools.robots.sim_gateway``). It never moves on its own: ``advance(now)`` steps it to host time,
so tests step it and the server steps it from a timer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

from ._results import MissionInfo, Proposal, RobotState, Waypoint
from ._types import Pose2D

TERMINAL: frozenset[str] = frozenset({"arrived", "failed", "timed_out", "cancelled"})


class SimRobotConfig(BaseModel):
    """Limits of the default (simulated) robot and its host deadlines (the gate and the validators
    use the same numbers)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_speed_mps: float = Field(default=0.40, gt=0.0, le=0.40)
    max_turn_rps: float = Field(default=0.45, gt=0.0, le=0.45)
    position_tolerance_m: float = Field(default=0.02, gt=0.0, le=1.0)
    timeout_factor: float = Field(
        default=2.0, ge=1.0, le=20.0, description="deadline = factor * estimate + slack"
    )
    timeout_slack_s: float = Field(default=10.0, ge=0.0, le=600.0)
    fail_after_s: float = Field(
        default=1.0, gt=0.0, le=600.0, description="the injected abort fault fires after"
    )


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
