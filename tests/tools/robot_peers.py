"""Helpers for the robot-adapter tests: the wall room scene, peer processes, a wall-clock loop, and
the checks every adapter's tests share (a released goal through the door, nothing new for a lost
robot)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from scene_model import (
    AABB,
    OBB,
    LabelCandidate,
    ObjectQuality,
    RobotPose,
    SceneBounds,
    SceneModel,
    SceneObject,
)
from tools import ProposalResult, RobotUnavailableError, ToolContext, execute
from tools._planning import Footprint, pose_collisions
from tools.robots import AdapterGateway

ROOT = Path(__file__).resolve().parents[2]


def box(oid: int, label: str, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> SceneObject:
    c = tuple((a + b) / 2 for a, b in zip(lo, hi, strict=True))
    s = tuple(b - a for a, b in zip(lo, hi, strict=True))
    return SceneObject(
        id=oid,
        label=label,
        label_confidence=0.9,
        candidate_labels=(LabelCandidate(label=label, confidence=0.9),),
        centroid=c,  # type: ignore[arg-type]
        aabb=AABB(min=lo, max=hi),
        obb=OBB(center=c, extent=s),  # type: ignore[arg-type]
        coverage=0.5,
        quality=ObjectQuality(psnr_db=20.0, views=3, pixels=100, last_observed=1.0),
        first_seen=1.0,
        last_seen=1.0,
    )


def wall_room(version: int = 1, gap: bool = True) -> SceneModel:
    """8 x 6 m room split by a wall at x = 4 (a 1.2 m door at y in [4.4, 5.6] when ``gap``); a
    table on the far side; the robot at (1, 1) facing +x."""
    objs = [box(1, "table", (6.0, 1.0, 0.0), (7.0, 2.0, 0.75))]
    if gap:
        objs += [
            box(2, "wall", (3.9, 0.0, 0.0), (4.1, 4.4, 2.5)),
            box(3, "wall", (3.9, 5.6, 0.0), (4.1, 6.0, 2.5)),
        ]
    else:
        objs += [box(2, "wall", (3.9, 0.0, 0.0), (4.1, 6.0, 2.5))]
    return SceneModel(
        version=version,
        timestamp=float(version),
        bounds=SceneBounds(aabb=AABB(min=(0.0, 0.0, 0.0), max=(8.0, 6.0, 3.0))),
        robot=RobotPose(position=(1.0, 1.0, 0.0), yaw=0.0, timestamp=1.0),
        objects=tuple(objs),
    )


def domain_id() -> int:
    """A ROS domain id unique to this test process (Fast DDS allows 0..232)."""
    return 30 + os.getpid() % 190


def spawn(module: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    e = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.Popen(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=e,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_for(
    pred: Callable[[], bool], timeout: float, step: float = 0.02, tick: Callable[[], None] | None = None
) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if tick is not None:
            tick()
        if pred():
            return True
        time.sleep(step)
    return False


def release(ctx: ToolContext, **args: object) -> str:
    """Propose ``navigate_to(**args)``, accept it and release it; the mission id."""
    r = execute(ctx, "navigate_to", args)
    assert isinstance(r, ProposalResult)
    ctx.proposals.mark(r.proposal.proposal_id, "accepted")
    return ctx.execute_proposal(r.proposal.proposal_id).mission_id


def drive_through_the_door(ctx: ToolContext, gw: AdapterGateway, mid: str, radius_m: float) -> None:
    """Follow mission ``mid`` (to (6, 4) beyond the wall) to its end: it arrives, within 5 cm, and
    no reported pose came within ``radius_m`` of a ground-truth footprint (it took the door)."""
    trail: list[tuple[float, float]] = []

    def tick() -> None:
        ctx.advance()
        p = gw.pose()
        if p is not None:
            trail.append((p.x, p.y))

    assert wait_for(lambda: gw.mission(mid).status in ("arrived", "failed", "timed_out"), 120.0, tick=tick)
    assert gw.mission(mid).status == "arrived", gw.mission(mid)

    def at_goal() -> bool:
        p = gw.pose()
        return p is not None and math.hypot(p.x - 6.0, p.y - 4.0) < 0.05

    # the pose and the goal status are separate topics: DDS orders neither against the other, so the
    # last pose may land a little after the status that says the robot arrived
    assert wait_for(at_goal, 5.0, tick=tick), gw.pose()
    truth = [
        Footprint(o.id, o.label, o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])
        for o in wall_room().objects
    ]
    assert pose_collisions(trail, truth, (0.0, 0.0, 8.0, 6.0), radius_m) == 0
    assert max(y for _, y in trail) > 4.4  # it went through the door, not through the wall
    assert gw.ack_latencies_s  # the robot acknowledged (latency is bench/robot_loop.py's business)


def nothing_new_for_a_lost_robot(ctx: ToolContext, gw: AdapterGateway) -> None:
    """An accepted proposal for a robot the gateway lost raises and sends nothing."""
    n = len(gw.missions())
    r = execute(ctx, "navigate_to", {"object_id": 1})
    assert isinstance(r, ProposalResult)
    ctx.proposals.mark(r.proposal.proposal_id, "accepted")
    with pytest.raises(RobotUnavailableError):
        ctx.execute_proposal(r.proposal.proposal_id)
    assert len(gw.missions()) == n
