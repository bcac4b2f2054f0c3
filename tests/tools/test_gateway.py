"""AdapterGateway over the in-process SimAdapter: the protocol's states, host timeouts, at-most-once
dispatch, typed cancel no-ops, rejections and a robot that goes silent (no processes, fast)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from scene_model import SceneStore, open_store
from tools import ProposalResult, RobotUnavailableError, SimClock, ToolContext, execute
from tools.robots import AdapterGateway, GatewayConfig, GoalState, NavGoal, SimAdapter

sys.path.insert(0, str(Path(__file__).parent))

from robot_peers import nothing_new_for_a_lost_robot, release, wall_room
from scene_fixture import FAST


@pytest.fixture
def store(tmp_path: Path) -> SceneStore:
    s = open_store(f"sqlite:///{tmp_path / 'g.db'}")
    s.publish(wall_room())
    return s


def _ctx(store: SceneStore) -> tuple[ToolContext, AdapterGateway, SimAdapter]:
    sim = SimAdapter()
    gw = AdapterGateway(sim, GatewayConfig())
    return ToolContext(store, FAST, robot=gw, clock=SimClock()), gw, sim


def _run(ctx: ToolContext, mid: str, seconds: float) -> None:
    for _ in range(int(seconds / 0.1)):
        ctx.advance(0.1)
        if ctx.robot.mission(mid).status in ("arrived", "failed", "timed_out", "cancelled"):
            return


def test_mission_over_the_adapter_follows_the_path_and_arrives(store: SceneStore) -> None:
    ctx, gw, sim = _ctx(store)
    r = execute(ctx, "start_mission", {"mission": "inspect", "target_ids": [1]})
    assert isinstance(r, ProposalResult)
    ctx.proposals.mark(r.proposal.proposal_id, "accepted")
    mid = ctx.execute_proposal(r.proposal.proposal_id).mission_id
    assert ctx.execute_proposal(r.proposal.proposal_id).mission_id == mid  # released once
    _run(ctx, mid, 600)
    m = gw.mission(mid)
    assert m.status == "arrived" and m.cause is None
    assert gw.goals_sent == len(r.proposal.waypoints) and len(gw.missions()) == 1
    last = r.proposal.waypoints[-1].pose
    p = gw.pose()
    assert p is not None and math.hypot(p.x - last.x, p.y - last.y) < 1e-6
    assert sim.drive is not None and max(y for _, y in sim.drive.trail) > 4.4  # through the door


def test_start_twice_for_one_proposal_is_one_dispatch(store: SceneStore) -> None:
    ctx, gw, _ = _ctx(store)
    r = execute(ctx, "navigate_to", {"object_id": 1})
    assert isinstance(r, ProposalResult)
    first = gw.start(r.proposal, 0.0)
    again = gw.start(r.proposal, 0.1)
    assert again.mission_id == first.mission_id and gw.duplicate_dispatch_refused == 1 and gw.goals_sent == 1
    gw.cancel(first.mission_id, 1.0)
    assert gw.prune(before=2.0) == [first.mission_id] and gw.missions() == []
    with pytest.raises(RobotUnavailableError):  # pruned, still never dispatched twice
        gw.start(r.proposal, 3.0)
    assert gw.goals_sent == 1


@pytest.mark.parametrize(
    ("fault", "status", "cause"),
    [("abort", "failed", "aborted"), ("reject", "failed", "rejected"), ("stall", "timed_out", "timeout")],
)
def test_faults_are_attributed_to_the_robot(store: SceneStore, fault: str, status: str, cause: str) -> None:
    ctx, gw, sim = _ctx(store)
    ctx.view()
    sim.inject_fault(fault)  # type: ignore[arg-type]
    mid = release(ctx, object_id=1)
    _run(ctx, mid, 300)
    m = gw.mission(mid)
    assert (m.status, m.cause) == (status, cause) and m.message.endswith("[robot]")
    if fault == "stall":  # the host's deadline cancelled the goal on the robot
        assert sim.stats().cancels == 1


def test_cancel_and_the_typed_noop(store: SceneStore) -> None:
    ctx, gw, sim = _ctx(store)
    mid = release(ctx, object_id=1)
    ctx.advance(1.0)
    assert gw.cancel(mid, ctx.clock.now()) == [mid]
    assert gw.mission(mid).status == "cancelled"
    assert gw.cancel(mid, ctx.clock.now()) == []  # finished: nothing to cancel
    gid = gw._missions[mid].goal_ids[-1]
    assert sim.cancel(gid).outcome == "already_finished"
    assert sim.cancel("nope").outcome == "unknown_goal"
    assert sim.stats().cancel_noops == 2


def test_silent_robot_fails_the_mission_and_gets_nothing_new(store: SceneStore) -> None:
    ctx, gw, sim = _ctx(store)
    mid = release(ctx, object_id=1)
    ctx.advance(1.0)
    sim.inject_fault("die")
    ctx.advance(0.1)
    m = gw.mission(mid)
    assert (m.status, m.cause) == ("failed", "connection_lost")
    nothing_new_for_a_lost_robot(ctx, gw)


def test_goal_model_refuses_bad_numbers() -> None:
    with pytest.raises(ValueError):
        NavGoal(goal_id="g", x=math.nan, y=0.0, yaw=0.0)
    with pytest.raises(ValueError):
        NavGoal(goal_id="g b", x=0.0, y=0.0, yaw=0.0)
    with pytest.raises(ValueError):
        NavGoal(goal_id="g", x=0.0, y=0.0, yaw=0.0, timeout_s=-1)
    assert GoalState.SUCCEEDED.value == "succeeded"
