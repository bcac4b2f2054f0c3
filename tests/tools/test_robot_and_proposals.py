"""Robot tools only propose; the default robot (the simulator adapter behind the gateway) obeys its
limits; proposal bookkeeping for the gate."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from scene_model import open_store
from tools import (
    NoFreeGoalError,
    OutOfBoundsError,
    Pose2D,
    ProposalResult,
    ProposalStateError,
    RobotUnavailableError,
    ToolContext,
    UnresolvableObjectError,
    execute,
    revalidate_proposal,
)
from tools._boxes import point_box_distance
from tools._robot import estimate_duration
from tools.robots import AdapterGateway, SimAdapter

sys.path.insert(0, str(Path(__file__).parent))

from scene_fixture import FAST, scene


def propose(ctx: ToolContext, name: str, **args: object) -> ProposalResult:
    r = execute(ctx, name, args)
    assert isinstance(r, ProposalResult)
    return r


def drive(ctx: ToolContext, seconds: float, dt: float = 0.1) -> None:
    for _ in range(round(seconds / dt)):
        ctx.advance(dt)


def test_navigate_to_object_goal_is_free_at_standoff_and_faces_it(ctx: ToolContext) -> None:
    r = propose(ctx, "navigate_to", object_id=1)
    p = r.proposal
    assert p.status == "pending" and r.requires_confirmation and p.scene_version == 2
    assert len(p.waypoints) == 1
    g = p.waypoints[0].pose
    table = ctx.view().by_id[1]
    flat = (g.x, g.y, 0.3)  # footprint distance, at the table's height
    assert point_box_distance(flat, table.aabb) == pytest.approx(1.2, abs=1e-6)
    assert math.atan2(3.0 - g.y, 4.0 - g.x) == pytest.approx(g.yaw)
    for o in ctx.view().active:  # not inside any box
        b = o.aabb
        assert not (b.min[0] <= g.x <= b.max[0] and b.min[1] <= g.y <= b.max[1])
    assert ctx.robot.pose() == Pose2D(x=6.0, y=1.0, yaw=math.pi / 2)
    drive(ctx, 30.0)  # nothing moves without acceptance
    assert ctx.robot.pose() == Pose2D(x=6.0, y=1.0, yaw=math.pi / 2)


def test_navigate_to_absorbed_id_goes_to_survivor(ctx: ToolContext) -> None:
    p = propose(ctx, "navigate_to", object_id=9).proposal
    assert p.targets[0].resolved_id == 3 and p.targets[0].via_merge
    assert "merged" in p.message


def test_bad_goals_are_refused(ctx: ToolContext) -> None:
    with pytest.raises(OutOfBoundsError) as e:
        execute(ctx, "navigate_to", {"point": [20.0, 1.0, 0.0]})
    assert e.value.field == "point" and "outside the map" in e.value.reason
    with pytest.raises(OutOfBoundsError) as e:
        execute(ctx, "navigate_to", {"point": [4.0, 3.0, 0.0]})
    assert "object 1" in e.value.reason
    with pytest.raises(NoFreeGoalError):
        execute(ctx, "navigate_to", {"object_id": 1, "standoff_m": 5.0})
    assert ctx.proposals.list() == []


def test_accept_release_and_drive_within_limits(ctx: ToolContext) -> None:
    p = propose(ctx, "navigate_to", object_id=1).proposal
    with pytest.raises(ProposalStateError):
        ctx.execute_proposal(p.proposal_id)  # not accepted yet
    ctx.proposals.mark(p.proposal_id, "accepted")
    m = ctx.execute_proposal(p.proposal_id)
    assert m.status == "accepted"
    assert ctx.execute_proposal(p.proposal_id).mission_id == m.mission_id  # released once
    assert len(ctx.robot.missions()) == 1
    start = Pose2D(x=6.0, y=1.0, yaw=math.pi / 2)
    expected = estimate_duration(start, p.waypoints, 0.40, 0.45)
    t = 0.0
    while ctx.robot.mission(m.mission_id).status != "arrived":
        ctx.advance(0.1)
        t += 0.1
        assert t < 60
    # The stepped integration agrees with the closed-form duration (the reference).
    assert t == pytest.approx(expected, abs=0.11)
    robot = ctx.robot
    drive_model = _sim(ctx).drive
    assert drive_model is not None and drive_model.max_observed_speed > 0.0
    assert drive_model.max_observed_speed <= 0.40 + 1e-9 and drive_model.max_observed_turn <= 0.45 + 1e-9
    goal = p.waypoints[0].pose
    pose = robot.pose()
    assert (
        pose is not None
        and (pose.x, pose.y) == pytest.approx((goal.x, goal.y))
        and pose.yaw == pytest.approx(goal.yaw)
    )
    assert ctx.scene_with_robot().robot is not None
    assert ctx.scene_with_robot().robot.position[:2] == pytest.approx((goal.x, goal.y))  # type: ignore[union-attr]


def _sim(ctx: ToolContext) -> SimAdapter:
    """The default robot is the simulator adapter behind the gateway, not a special case."""
    assert isinstance(ctx.robot, AdapterGateway) and isinstance(ctx.robot.adapter, SimAdapter)
    return ctx.robot.adapter


def test_cancel_is_immediate_and_declines_pending(ctx: ToolContext) -> None:
    p = propose(ctx, "navigate_to", object_id=5).proposal
    ctx.proposals.mark(p.proposal_id, "accepted")
    m = ctx.execute_proposal(p.proposal_id)
    drive(ctx, 2.0)
    pending = propose(ctx, "navigate_to", object_id=6).proposal
    r = execute(ctx, "cancel_mission", {})
    assert r.cancelled == [m.mission_id] and r.declined_proposals == [pending.proposal_id]  # type: ignore[attr-defined]
    before = ctx.robot.pose()
    drive(ctx, 5.0)
    assert ctx.robot.pose() == before
    assert ctx.robot.mission(m.mission_id).status == "cancelled"
    assert ctx.proposals.get(pending.proposal_id).status == "declined"


@pytest.mark.parametrize(
    ("fault", "status", "cause"),
    [("abort", "failed", "aborted"), ("stall", "timed_out", "timeout"), ("die", "failed", "connection_lost")],
)
def test_faults(ctx: ToolContext, fault: str, status: str, cause: str) -> None:
    robot = ctx.robot
    sim = _sim(ctx)
    p = propose(ctx, "navigate_to", object_id=1).proposal
    ctx.proposals.mark(p.proposal_id, "accepted")
    if fault != "die":
        sim.inject_fault(fault)  # type: ignore[arg-type]
    m = ctx.execute_proposal(p.proposal_id)
    if fault == "die":
        drive(ctx, 1.0)
        sim.inject_fault("die")
    drive(ctx, 60.0, dt=0.5)
    done = robot.mission(m.mission_id)
    assert done.status == status and done.cause == cause and "[robot]" in done.message
    if fault == "die":
        p2 = propose(ctx, "navigate_to", object_id=5).proposal
        ctx.proposals.mark(p2.proposal_id, "accepted")
        with pytest.raises(RobotUnavailableError):
            ctx.execute_proposal(p2.proposal_id)
        assert not robot.state().connected


def test_proposal_supersede_expire_and_states(ctx: ToolContext) -> None:
    a = propose(ctx, "navigate_to", object_id=1).proposal
    b = propose(ctx, "start_mission", mission="inspect", target_ids=[1, 8])
    assert b.superseded == [a.proposal_id]
    assert ctx.proposals.get(a.proposal_id).status == "superseded"
    with pytest.raises(ProposalStateError):
        ctx.proposals.mark(a.proposal_id, "accepted")
    assert b.proposal.mission == "inspect" and len(b.proposal.waypoints) >= 2
    assert {w.target.resolved_id for w in b.proposal.waypoints if w.target} == {1, 8}
    ctx.advance(61.0)
    assert ctx.proposals.get(b.proposal.proposal_id).status == "expired"
    with pytest.raises(ProposalStateError):
        ctx.proposals.mark(b.proposal.proposal_id, "accepted")
    patrol = propose(ctx, "start_mission", mission="patrol", target_ids=[5, 6]).proposal
    assert patrol.waypoints[-1].note == "back to the start"


def test_revalidate_redirects_merges_and_refuses_removed(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'r.db'}")
    try:
        store.publish(scene(1))
        ctx = ToolContext(store, FAST)
        to_nine = propose(ctx, "navigate_to", object_id=9, standoff_m=1.0).proposal
        assert to_nine.targets[0].resolved_id == 9
        other = ToolContext(store, FAST)  # another session's proposal to the plant
        to_plant = execute(other, "navigate_to", {"object_id": 10})
        store.publish(scene(2))  # 9 merged into 3, 10 removed
        updated, notes = revalidate_proposal(ctx, to_nine.proposal_id)
        assert updated.targets[0].resolved_id == 3 and updated.scene_version == 2
        assert notes and "merged into 3" in notes[0]
        assert updated.waypoints[0].pose != to_nine.waypoints[0].pose
        with pytest.raises(UnresolvableObjectError):
            revalidate_proposal(other, to_plant.proposal.proposal_id)  # type: ignore[attr-defined]
    finally:
        store.close()


def test_a_patrol_that_starts_next_to_furniture_ends_on_free_floor_beside_it(tmp_path: Path) -> None:
    """The robot stands 0.2 m from the sofa (inside its radius, as a mapper's camera path can): a
    goal there is refused, so the patrol comes back to the nearest free floor next to the start
    instead of failing as a whole (before: NoPathError for every patrol from such a pose)."""
    store = open_store(f"sqlite:///{tmp_path / 'p.db'}")
    try:
        store.publish(scene(2))
        ctx = ToolContext(store, FAST)
        ctx.view()
        start = Pose2D(x=1.85, y=3.0, yaw=0.0)  # the sofa spans x 0.75..1.65
        ctx.robot.set_pose(start)
        p = propose(ctx, "start_mission", mission="patrol", target_ids=[1, 6]).proposal
        home = p.waypoints[-1]
        assert home.note.startswith("back next to the start")
        d = math.hypot(home.pose.x - start.x, home.pose.y - start.y)
        assert 0.0 < d <= ctx.config.planner.escape_m
        sofa = scene(2).object(5)
        assert sofa is not None
        b, x, y = sofa.aabb, home.pose.x, home.pose.y
        assert math.hypot(max(b.min[0] - x, 0.0, x - b.max[0]), max(b.min[1] - y, 0.0, y - b.max[1])) >= 0.3
        # a free start is still the patrol's end, exactly
        ctx.robot.set_pose(Pose2D(x=6.0, y=1.0, yaw=0.0))
        q = propose(ctx, "start_mission", mission="patrol", target_ids=[1, 6]).proposal
        assert q.waypoints[-1].note == "back to the start"
        assert (q.waypoints[-1].pose.x, q.waypoints[-1].pose.y) == (6.0, 1.0)
    finally:
        store.close()
