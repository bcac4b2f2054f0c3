"""Collision-free goals: the occupancy grid, A*, reachable standoff goals, no-path refusals, the
simulated robot following the planned path, and the gate re-planning at acceptance."""

from __future__ import annotations

import heapq
import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from router import ConfirmationGate, GateStatus
from scene_model import (
    SceneModel,
    SceneStore,
    open_store,
)
from tools import NoPathError, ProposalResult, ToolContext, execute
from tools._planning import (
    Footprint,
    OccupancyGrid,
    astar,
    blocked_reference,
    build_grid,
    components_reference,
    grid_for,
    path_collisions,
    segment_rect_distance,
    shortest_cells,
)
from tools.robots import AdapterGateway, SimAdapter

sys.path.insert(0, str(Path(__file__).parent))

import itertools

from robot_peers import wall_room
from scene_fixture import FAST

R = FAST.safety.robot_radius_m


@pytest.fixture
def wall_store(tmp_path: Path) -> SceneStore:
    s = open_store(f"sqlite:///{tmp_path / 'walls.db'}")
    s.publish(wall_room(1, gap=True))
    return s


def _propose(ctx: ToolContext, name: str, **args: object) -> ProposalResult:
    r = execute(ctx, name, args)
    assert isinstance(r, ProposalResult)
    return r


def _polyline(ctx: ToolContext, r: ProposalResult) -> list[tuple[float, float]]:
    start = (1.0, 1.0)
    pts = [start]
    for w in r.proposal.waypoints:
        pts += [(v.x, v.y) for v in w.path] + [(w.pose.x, w.pose.y)]
    return pts


def _truth(scene: SceneModel) -> tuple[list[Footprint], tuple[float, float, float, float]]:
    fps = [
        Footprint(o.id, o.label, o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])
        for o in scene.objects
    ]
    b = scene.bounds.aabb
    return fps, (b.min[0], b.min[1], b.max[0], b.max[1])


def test_grid_matches_the_per_cell_reference(ctx: ToolContext, wall_store: SceneStore) -> None:
    for c in (ctx, ToolContext(wall_store, FAST)):
        view = c.view()
        grid = build_grid(view, c.config)
        assert np.array_equal(grid.blocked, blocked_reference(view, c.config))
        assert grid.blocked.any() and not grid.blocked.all()
        # the same partition into connected free components as the flood fill
        ref = components_reference(grid.blocked)
        lab = grid.labels
        pairs = {(int(a), int(b)) for a, b in zip(lab.ravel(), ref.ravel(), strict=True)}
        assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})
        assert grid_for(view, c.config) is grid_for(view, c.config)  # cached per version


def _dijkstra(blocked: np.ndarray, s: tuple[int, int], g: tuple[int, int]) -> float:
    ny, nx = blocked.shape
    dist = {s: 0.0}
    heap = [(0.0, s)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == g:
            return d
        if d > dist[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if not (dr or dc):
                    continue
                rr, cc = r + dr, c + dc
                if not (0 <= rr < ny and 0 <= cc < nx) or blocked[rr, cc]:
                    continue
                if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                    continue
                nd = d + math.hypot(dr, dc)
                if nd < dist.get((rr, cc), math.inf) - 1e-12:
                    dist[(rr, cc)] = nd
                    heapq.heappush(heap, (nd, (rr, cc)))
    return math.inf


def test_astar_is_optimal_against_dijkstra() -> None:
    rng = random.Random(7)
    for _ in range(30):
        blocked = np.array([[rng.random() < 0.3 for _ in range(25)] for _ in range(20)])
        s, g = (0, 0), (19, 24)
        blocked[s] = blocked[g] = False
        grid = OccupancyGrid(0.0, 0.0, 1.0, blocked, (), (0.0, 0.0, 25.0, 20.0), 0.0, 0.0, 1)
        ref = _dijkstra(blocked, s, g)
        for got in (astar(grid, s, g, 10**6), shortest_cells(grid, s, g)):  # reference, fast path
            if got is None:
                assert ref == math.inf
                continue
            cells, _ = got
            assert cells[0] == s and cells[-1] == g
            assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in itertools.pairwise(cells))
            cost = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(cells))
            assert cost == pytest.approx(ref)
            assert all(not blocked[c] for c in cells)


def test_segment_rect_distance() -> None:
    f = Footprint(1, "box", 0.0, 0.0, 1.0, 1.0)
    assert segment_rect_distance((-1.0, 0.5), (2.0, 0.5), f) == 0.0  # through it
    assert segment_rect_distance((-1.0, 2.0), (2.0, 2.0), f) == pytest.approx(1.0)
    assert segment_rect_distance((2.0, 2.0), (3.0, 3.0), f) == pytest.approx(math.sqrt(2))
    assert segment_rect_distance((1.5, -1.0), (-1.0, 1.5), f) == 0.0  # cuts the corner
    assert segment_rect_distance((2.0, -1.0), (-1.0, 2.0), f) == pytest.approx(0.0, abs=1e-12)  # touches


def test_goal_behind_a_wall_goes_through_the_door(wall_store: SceneStore) -> None:
    ctx = ToolContext(wall_store, FAST)
    r = _propose(ctx, "navigate_to", point=[6.0, 4.0, 0.0])
    wp = r.proposal.waypoints[0]
    assert wp.path, "the straight line crosses the wall: the path must bend"
    pts = _polyline(ctx, r)
    fps, bounds = _truth(wall_room(1, gap=True))
    assert path_collisions(pts, fps, bounds, R) == 0
    assert path_collisions([(1.0, 1.0), (6.0, 4.0)], fps, bounds, R) == 1  # the straight line would hit
    assert any(4.4 + R <= v.y <= 5.6 - R for v in wp.path)  # through the door
    assert wp.path_length_m is not None and wp.path_length_m > math.hypot(5.0, 3.0)
    # the object goal on the far side is reachable too and faces the table
    t = _propose(ctx, "navigate_to", object_id=1).proposal.waypoints[0]
    assert (
        t.pose.x > 4.1 + R
        and path_collisions([(1.0, 1.0), *[(v.x, v.y) for v in t.path], (t.pose.x, t.pose.y)], fps, bounds, R)
        == 0
    )


def test_no_path_is_refused_before_any_proposal(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'closed.db'}")
    try:
        store.publish(wall_room(1, gap=False))
        ctx = ToolContext(store, FAST)
        with pytest.raises(NoPathError) as e:
            execute(ctx, "navigate_to", {"point": [6.0, 4.0, 0.0]})
        assert e.value.field == "point" and e.value.code == "no_path"
        with pytest.raises(NoPathError) as e2:
            execute(ctx, "navigate_to", {"object_id": 1})
        assert e2.value.field == "object_id" and "no collision-free path" in e2.value.reason
        with pytest.raises(NoPathError):
            execute(ctx, "start_mission", {"mission": "inspect", "target_ids": [1]})
        assert ctx.proposals.list() == []
        # the gate turns it into a typed refusal
        from router import ToolCallDecision

        out = ConfirmationGate(ctx).propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 1}))
        assert out.status is GateStatus.REFUSED and out.refuse is not None and out.refuse.policy == "no_path"
        assert ctx.proposals.list() == [] and ctx.robot.missions() == []
    finally:
        store.close()


def test_simulated_robot_follows_the_path_and_never_enters_an_obstacle(wall_store: SceneStore) -> None:
    ctx = ToolContext(wall_store, FAST)
    r = _propose(ctx, "start_mission", mission="inspect", target_ids=[1])
    ctx.proposals.mark(r.proposal.proposal_id, "accepted")
    m = ctx.execute_proposal(r.proposal.proposal_id)
    fps, bounds = _truth(wall_room(1, gap=True))
    t = 0.0
    prev = ctx.robot.pose()
    assert prev is not None
    while ctx.robot.mission(m.mission_id).status not in ("arrived", "failed", "timed_out"):
        ctx.advance(0.2)
        t += 0.2
        assert t < 400
        pose = ctx.robot.pose()
        assert pose is not None
        assert path_collisions([(prev.x, prev.y), (pose.x, pose.y)], fps, bounds, R) == 0, (prev, pose)
        prev = pose
    assert ctx.robot.mission(m.mission_id).status == "arrived"
    robot = ctx.robot  # the default robot: the simulator adapter behind the gateway
    assert isinstance(robot, AdapterGateway) and isinstance(robot.adapter, SimAdapter)
    d = robot.adapter.drive
    assert d is not None and d.max_observed_speed <= 0.40 + 1e-9 and d.max_observed_turn <= 0.45 + 1e-9
    last = r.proposal.waypoints[-1].pose
    assert (prev.x, prev.y) == pytest.approx((last.x, last.y))


def test_gate_replans_at_acceptance_and_refuses_a_now_blocked_path(wall_store: SceneStore) -> None:
    ctx = ToolContext(wall_store, FAST)
    gate = ConfirmationGate(ctx)
    from router import ToolCallDecision

    staged = gate.propose(ToolCallDecision(name="navigate_to", arguments={"point": [6.0, 4.0, 0.0]}))
    assert staged.status is GateStatus.PROPOSED and staged.proposal_id is not None
    wall_store.publish(wall_room(2, gap=False))  # the door closed after the proposal was staged
    out = gate.accept(staged.proposal_id, role="operator")
    assert out.status is GateStatus.REFUSED and out.refuse is not None and out.refuse.policy == "no_path"
    assert ctx.proposals.get(staged.proposal_id).status == "declined"
    assert ctx.robot.missions() == []
    # and a path that changed is re-planned on the newest map (the door moved)
    again = gate.propose(ToolCallDecision(name="navigate_to", arguments={"point": [2.0, 4.0, 0.0]}))
    assert again.status is GateStatus.PROPOSED and again.proposal_id is not None
    done = gate.accept(again.proposal_id, role="operator")
    assert done.status is GateStatus.EXECUTED and done.proposal is not None
    assert done.proposal.scene_version == 2
