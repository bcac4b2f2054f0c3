"""Reinspect missions report the target's quality before and after the new views were fused, and
attribute every other outcome; nothing is retried."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from scene_model import ObjectQuality, SceneModel, SceneStore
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


def _republish(store: SceneStore, oid: int, psnr: float, views: int, observed: float) -> SceneModel:
    """The mapper's next version: object ``oid`` re-measured from views taken at ``observed``."""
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
    nxt = last.model_copy(
        update={"version": last.version + 1, "timestamp": last.timestamp + 1, "objects": objs}
    )
    store.publish(nxt)
    return nxt


def test_before_and_after_once_the_new_views_are_fused(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST)
    before = ctx.view().by_id[2].quality
    mid = _start(ctx, 2)
    rep = _status(ctx, mid).reinspect
    assert len(rep) == 1 and rep[0].outcome == "awaiting_views"
    assert rep[0].targets[0].psnr_before_db == before.psnr_db
    _drive(ctx, mid)
    assert ctx.robot.mission(mid).status == "arrived"
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].outcome == "awaiting_views"  # arrived, nothing fused yet
    # a version that did not re-observe the cup (same last_observed) does not count as "after"
    _republish(room_store, 1, 30.0, 9, 99.0)
    ctx.advance(0.5)
    assert _status(ctx, mid).reinspect[0].outcome == "awaiting_views"
    _republish(
        room_store, 2, (before.psnr_db or 0.0) + 3.0, before.views + 4, (before.last_observed or 0.0) + 50
    )
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    t = r.targets[0]
    assert r.outcome == "measured" and t.rose is True
    assert t.gain_db == pytest.approx(3.0) and t.coverage_after == 0.95 and t.views_after == before.views + 4


def test_no_new_views_within_the_wait_is_not_remeasured(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST.model_copy(update={"reinspect_wait_s": 5.0}))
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
