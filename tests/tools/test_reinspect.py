"""Reinspect missions report the target's quality before and in the map that holds the frames taken at
the mission's viewpoints (the first version whose robot pose, the newest fused frame's, is stamped at or
after the mission's end), and attribute every other outcome; nothing is retried."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from scene_model import ObjectQuality, RobotPose, SceneModel, SceneStore
from tools import MissionStatusResult, ProposalResult, ToolContext, execute
from tools.robots import AdapterGateway, SimAdapter

sys.path.insert(0, str(Path(__file__).parent))

from scene_fixture import FAST


def _start(ctx: ToolContext, oid: int) -> str:
    r = execute(ctx, "start_mission", {"mission": "reinspect", "target_ids": [oid]})
    assert isinstance(r, ProposalResult)
    ctx.proposals.mark(r.proposal.proposal_id, "accepted")
    return ctx.execute_proposal(r.proposal.proposal_id).mission_id


def _status(ctx: ToolContext, mid: str) -> MissionStatusResult:
    r = execute(ctx, "mission_status", {"mission_id": mid})
    assert isinstance(r, MissionStatusResult)
    return r


def _drive(ctx: ToolContext, mid: str, limit_s: float = 300.0) -> None:
    t = 0.0
    while ctx.robot.mission(mid).status in ("accepted", "running"):
        ctx.advance(0.5)
        t += 0.5
        assert t < limit_s


def _republish(
    store: SceneStore, oid: int, psnr: float, views: int, observed: float, fused_until: float | None = None
) -> SceneModel:
    """The mapper's next version: object ``oid`` re-measured from views taken at ``observed``; its robot
    pose (the newest fused frame's) stamped ``fused_until`` (None: kept as it was)."""
    last = store.latest()
    objs = tuple(
        o.model_copy(
            update={
                "quality": ObjectQuality(psnr_db=psnr, views=views, pixels=500, last_observed=observed),
                "coverage": 0.95,
            }
        )
        if o.id == oid
        else o
        for o in last.objects
    )
    upd: dict[str, object] = {"version": last.version + 1, "timestamp": last.timestamp + 1, "objects": objs}
    if fused_until is not None:
        upd["robot"] = RobotPose(position=(6.0, 1.0, 1.0), yaw=0.0, timestamp=fused_until)
    nxt = last.model_copy(update=upd)
    store.publish(nxt)
    return nxt


def test_after_is_the_map_that_holds_the_missions_frames(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST)
    before = ctx.view().by_id[2].quality
    mid = _start(ctx, 2)
    rep = _status(ctx, mid).reinspect
    assert len(rep) == 1 and rep[0].outcome == "awaiting_views"
    assert rep[0].targets[0].psnr_before_db == before.psnr_db
    _drive(ctx, mid)
    assert ctx.robot.mission(mid).status == "arrived"
    end = ctx.clock.now()
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    assert r.outcome == "awaiting_views" and r.after_rule == "fused_to_mission_end"  # nothing fused yet
    # a version with a newer view of the cup whose map has not yet fused the frames up to the mission's
    # end (the mapper is behind): not "after" (the first-new-view rule took this one)
    _republish(
        room_store, 2, (before.psnr_db or 0.0) + 1.0, before.views + 1, end - 3.0, fused_until=end - 3.0
    )
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].outcome == "awaiting_views"
    # the map now holds every frame up to the mission's end
    _republish(
        room_store, 2, (before.psnr_db or 0.0) + 3.0, before.views + 4, end + 0.2, fused_until=end + 0.2
    )
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    t = r.targets[0]
    assert r.outcome == "measured" and t.rose is True and r.fused_until == pytest.approx(end + 0.2)
    assert t.gain_db == pytest.approx(3.0) and t.coverage_after == 0.95 and t.views_after == before.views + 4
    # later versions do not change the verdict
    _republish(room_store, 2, 1.0, before.views + 9, end + 5.0, fused_until=end + 5.0)
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].targets[0].gain_db == pytest.approx(3.0)


def test_a_map_that_never_catches_up_is_map_behind(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST.model_copy(update={"reinspect_wait_s": 5.0}))
    before = ctx.view().by_id[2].quality
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    end = ctx.clock.now()
    _republish(room_store, 2, 30.0, before.views + 2, end - 1.0, fused_until=end - 1.0)  # views, but behind
    for _ in range(12):
        ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    assert (r.outcome, r.cause) == ("not_remeasured", "map_behind") and r.targets[0].psnr_after_db is None


def test_frames_fused_that_did_not_show_the_target_are_not_reobserved(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST)
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    end = ctx.clock.now()
    _republish(room_store, 1, 30.0, 9, end + 0.5, fused_until=end + 0.5)  # the table, not the cup
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    assert (r.outcome, r.cause) == ("not_remeasured", "not_reobserved") and r.targets[0].psnr_after_db is None


def test_a_map_not_stamped_on_the_tools_clock_falls_back_to_the_first_new_view(
    room_store: SceneStore,
) -> None:
    # the mapper stamps its robot pose with stream time (seconds since its first frame), not the tools'
    # clock: the report cannot tell which frames the map holds and says so
    from tools._events import SimClock

    ctx = ToolContext(room_store, FAST, clock=SimClock(1.8e9))
    before = ctx.view().by_id[2].quality
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].after_rule == "first_new_view"
    _republish(room_store, 1, 30.0, 9, 99.0)  # a version that did not re-observe the cup does not count
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].outcome == "awaiting_views"
    _republish(room_store, 2, (before.psnr_db or 0.0) + 2.0, before.views + 1, 60.0, fused_until=60.0)
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    assert r.outcome == "measured" and r.targets[0].gain_db == pytest.approx(2.0) and r.fused_until is None


def test_no_new_views_within_the_wait_is_not_remeasured(room_store: SceneStore) -> None:
    from tools._events import SimClock

    ctx = ToolContext(room_store, FAST.model_copy(update={"reinspect_wait_s": 5.0}), clock=SimClock(1.8e9))
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    _republish(room_store, 1, 30.0, 9, 99.0)  # the map moves on, but never shows the cup again
    for _ in range(12):
        ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    assert (r.outcome, r.cause) == ("not_remeasured", "map_unchanged") and r.targets[0].psnr_after_db is None


def test_a_robot_failure_is_reported_not_retried(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST)
    assert isinstance(ctx.robot, AdapterGateway) and isinstance(ctx.robot.adapter, SimAdapter)
    ctx.robot.adapter.inject_fault("abort")
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    r = _status(ctx, mid).reinspect[0]
    assert (r.outcome, r.cause) == ("mission_failed", "aborted")
    assert len(ctx.robot.missions()) == 1  # nothing was sent again
