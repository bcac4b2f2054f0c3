"""Reinspect missions report the target's quality before and in the map that holds the frames taken at
the mission's viewpoints (the first version whose robot pose, the newest fused frame's, is stamped at or
after the mission's end), and attribute every other outcome; nothing is retried."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from scene_model import ObjectQuality, RobotPose, SceneModel, SceneStore, ViewScore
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


def _q(
    scores: list[tuple[int, float, int, float, float | None, int | None]], generation: int
) -> ObjectQuality:
    """An ObjectQuality from (view, timestamp, pixels, sse, predicted_sse, predicted_generation) rows, each
    rendered at ``generation``; psnr_db pooled as the mapper pools it."""
    vs = tuple(
        ViewScore(
            view=v,
            timestamp=t,
            pixels=n,
            sse=e,
            generation=generation,
            predicted_sse=p,
            predicted_generation=g,
        )
        for v, t, n, e, p, g in scores
    )
    return ObjectQuality(
        psnr_db=10 * np.log10(3 * sum(s.pixels for s in vs) / sum(s.sse for s in vs)),
        views=len(vs),
        pixels=sum(s.pixels for s in vs),
        last_observed=max(s.timestamp for s in vs),
        view_scores=vs,
        generation=generation,
    )


# at the start: two far views of the object, rendered well (0.3% MSE: 25.2 dB)
START = _q([(10, 1.0, 400, 3.6, 5.0, 9), (20, 2.0, 400, 3.6, 6.0, 19)], generation=30)


def test_same_views_rose_where_the_window_fell() -> None:
    """The mission's close view enters the window and pushes view 20 out; the map renders it worse than
    the far views (the pooled window PSNR falls) but far better than it predicted it before fusing it, and
    view 10 is rendered better too: the same views rose."""
    from tools._reinspect import same_views_psnr

    after = _q([(10, 1.0, 400, 3.0, 5.0, 9), (41, 6.0, 800, 24.0, 60.0, 40)], generation=45)
    assert after.psnr_db < START.psnr_db  # type: ignore[operator]  # the window rule: "fell"
    sv = same_views_psnr(START, after)
    assert sv is not None and (sv.same, sv.new, sv.unpredicted) == (1, 1, 0)
    assert sv.before_db == pytest.approx(10 * np.log10(3 * 1200 / (3.6 + 60.0)))
    assert sv.after_db == pytest.approx(10 * np.log10(3 * 1200 / (3.0 + 24.0)))
    assert sv.after_db > sv.before_db


def test_same_views_that_really_fell_are_reported_as_fell() -> None:
    from tools._reinspect import same_views_psnr

    # view 10 now rendered worse, the new view rendered worse than predicted: the map got worse there
    after = _q([(10, 1.0, 400, 8.0, 5.0, 9), (20, 2.0, 400, 3.6, 6.0, 19), (41, 6.0, 400, 9.0, 7.0, 40)], 45)
    sv = same_views_psnr(START, after)
    assert sv is not None and (sv.same, sv.new) == (2, 1) and sv.after_db < sv.before_db


def test_same_views_leave_out_what_is_not_the_same() -> None:
    from tools._reinspect import same_views_psnr

    after = _q(
        [
            (10, 1.0, 450, 3.0, 5.0, 9),  # its pixel set changed (a merge): left out
            (5, 0.5, 400, 1.0, None, None),  # an older view that joined the window (a merged object's)
            (41, 6.0, 400, 4.0, None, None),  # new, no prediction
            (42, 6.5, 400, 4.0, 9.0, 25),  # new, predicted by a map older than the start's (30)
            (43, 7.0, 400, 4.0, 8.0, 31),  # new, predicted by a map holding the start's frames
        ],
        45,
    )
    sv = same_views_psnr(START, after)
    assert sv is not None and (sv.same, sv.new, sv.unpredicted) == (0, 1, 2)
    assert sv.before_db == pytest.approx(10 * np.log10(3 * 400 / 8.0))
    assert sv.after_db == pytest.approx(10 * np.log10(3 * 400 / 4.0))
    # no per-view scores (an older mapper): nothing to pool, the window rule applies
    assert same_views_psnr(START, after.model_copy(update={"view_scores": ()})) is None
    assert same_views_psnr(ObjectQuality(), ObjectQuality()) is None


def _republish_quality(store: SceneStore, oid: int, q: ObjectQuality, fused_until: float | None) -> None:
    last = store.latest()
    objs = tuple(o.model_copy(update={"quality": q}) if o.id == oid else o for o in last.objects)
    upd: dict[str, object] = {"version": last.version + 1, "timestamp": last.timestamp + 1, "objects": objs}
    if fused_until is not None:
        upd["robot"] = RobotPose(position=(6.0, 1.0, 1.0), yaw=0.0, timestamp=fused_until)
    store.publish(last.model_copy(update=upd))


def test_the_report_counts_the_same_views_and_keeps_the_window_numbers(room_store: SceneStore) -> None:
    """Fails on the window rule: the pooled window PSNR fell (25.2 -> 21.1 dB), the same views rose."""
    ctx = ToolContext(room_store, FAST)
    _republish_quality(room_store, 2, START, fused_until=None)
    ctx.advance(0.5)
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    end = ctx.clock.now()
    after = _q([(10, 1.0, 400, 3.0, 5.0, 9), (41, 6.0, 800, 24.0, 60.0, 40)], generation=45)
    _republish_quality(room_store, 2, after, fused_until=end + 0.2)
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    t = r.targets[0]
    assert r.outcome == "measured" and t.rule == "same_views"
    assert t.psnr_before_db == pytest.approx(START.psnr_db) and t.psnr_after_db == pytest.approx(
        after.psnr_db
    )
    assert t.window_rose is False and t.window_gain_db == pytest.approx(after.psnr_db - START.psnr_db)  # type: ignore[operator]
    assert (t.same_views, t.new_views, t.new_views_unpredicted) == (1, 1, 0)
    assert t.rose is True and t.gain_db == pytest.approx(
        t.psnr_same_views_after_db - t.psnr_same_views_before_db  # type: ignore[operator]
    )
    assert t.gain_db > 3.0  # type: ignore[operator]


def test_without_view_scores_the_report_uses_the_window(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, FAST)
    before = ctx.view().by_id[2].quality
    mid = _start(ctx, 2)
    _drive(ctx, mid)
    end = ctx.clock.now()
    _republish(
        room_store, 2, (before.psnr_db or 0.0) - 1.0, before.views + 2, end + 0.2, fused_until=end + 0.2
    )
    ctx.advance(0.5)
    t = _status(ctx, mid).reinspect[0].targets[0]
    assert t.rule == "window" and t.rose is False and t.window_rose is False
    assert t.gain_db == pytest.approx(-1.0) and t.same_views is None


def _with_baselines(q: ObjectQuality, baselines: dict[int, list[tuple[str, float, int]]]) -> ObjectQuality:
    """``q`` with view -> [(key, sse, generation)] baseline scores added to its view scores."""
    from scene_model import BaselineScore

    vs = tuple(
        s.model_copy(
            update={
                "baselines": tuple(
                    BaselineScore(key=k, sse=e, generation=g) for k, e, g in baselines.get(s.view, [])
                )
            }
        )
        for s in q.view_scores
    )
    return q.model_copy(update={"view_scores": vs})


def test_a_new_views_before_is_the_missions_baseline_when_it_holds_the_start() -> None:
    """A new view's "before" is the mission's baseline (the map the mapper froze when it saw the mission
    start) when its generation holds the start's; else the prediction, as before. Fails on the old rule:
    there view 41's before is its prediction (a map that had already fused the approach: 6.0), so the
    same views fell; against the start map (60.0) they rose."""
    from tools._reinspect import same_views_psnr, view_pairs

    after = _q([(10, 1.0, 400, 3.6, 5.0, 9), (41, 6.0, 800, 12.0, 6.0, 40)], generation=45)
    plain = same_views_psnr(START, after, "p7")
    assert plain is not None and plain.after_db < plain.before_db  # the prediction rule: "fell"
    assert (plain.baseline, plain.predicted) == (0, 1)
    held = _with_baselines(after, {41: [("p3", 1.0, 35), ("p7", 60.0, 31)]})
    sv = same_views_psnr(START, held, "p7")
    assert sv is not None and (sv.same, sv.new, sv.unpredicted, sv.baseline, sv.predicted) == (1, 1, 0, 1, 0)
    assert sv.before_db == pytest.approx(10 * np.log10(3 * 1200 / (3.6 + 60.0)))
    assert sv.after_db == pytest.approx(10 * np.log10(3 * 1200 / (3.6 + 12.0)))
    assert sv.after_db > sv.before_db
    pairs = {p.view: p for p in view_pairs(START, held, "p7")}
    assert (pairs[10].before_from, pairs[41].before_from) == ("start", "baseline")
    assert (pairs[41].before_sse, pairs[41].before_generation) == (60.0, 31)
    # another mission's baseline is not this one's; a baseline older than the start map (30) is not "before"
    for other in ("p9", None):
        sv2 = same_views_psnr(START, held, other)
        assert sv2 is not None and (sv2.baseline, sv2.predicted) == (0, 1)
    old = _with_baselines(after, {41: [("p7", 60.0, 29)]})
    sv3 = same_views_psnr(START, old, "p7")
    assert sv3 is not None and (sv3.baseline, sv3.predicted) == (0, 1)
    # no prediction but a baseline: scored by the baseline, not left out
    bare = _q([(10, 1.0, 400, 3.6, 5.0, 9), (41, 6.0, 800, 12.0, None, None)], generation=45)
    sv4 = same_views_psnr(START, _with_baselines(bare, {41: [("p7", 60.0, 31)]}), "p7")
    assert sv4 is not None and (sv4.new, sv4.unpredicted, sv4.baseline) == (1, 0, 1)


def test_the_report_scores_new_views_by_the_missions_baseline(room_store: SceneStore) -> None:
    """Through the tools: the baseline keyed by the mission's proposal id is the new view's "before";
    the report counts which "before" each new view had. Fails on the old report (prediction: fell)."""
    ctx = ToolContext(room_store, FAST)
    _republish_quality(room_store, 2, START, fused_until=None)
    ctx.advance(0.5)
    mid = _start(ctx, 2)
    pid = ctx.robot.mission(mid).proposal_id
    _drive(ctx, mid)
    end = ctx.clock.now()
    after = _q([(10, 1.0, 400, 3.6, 5.0, 9), (41, 6.0, 800, 12.0, 6.0, 40), (42, 6.5, 400, 6.0, 5.0, 41)], 45)
    after = _with_baselines(after, {41: [(pid, 60.0, 31)]})  # view 42: no baseline, its prediction stands
    _republish_quality(room_store, 2, after, fused_until=end + 0.2)
    ctx.advance(0.5)
    t = _status(ctx, mid).reinspect[0].targets[0]
    assert t.rule == "same_views" and (t.same_views, t.new_views, t.new_views_unpredicted) == (1, 2, 0)
    assert (t.new_views_baseline, t.new_views_predicted) == (1, 1)
    assert t.psnr_same_views_before_db == pytest.approx(10 * np.log10(3 * 1600 / (3.6 + 60.0 + 5.0)))
    assert t.psnr_same_views_after_db == pytest.approx(10 * np.log10(3 * 1600 / (3.6 + 12.0 + 6.0)))
    assert t.rose is True


def test_the_mapper_reads_the_running_reinspect_missions_from_the_store(tmp_path: Path) -> None:
    """The channel to a mapper in another process: the tools' missions in the store's agent tables, read
        through ``AgentStateStore.active_missions`` on a connection of its own (the tools' MissionInfo JSON
        read as a brief: kind, targets, the proposal's scene); ended missions are not listed, unless they ended
    within ``ended_within_s`` of the newest update."""
    from scene_fixture import publish

    from scene_model import AgentStateStore, open_store

    url = f"sqlite:///{tmp_path / 'room.db'}"
    store = open_store(url)
    publish(store, 2)
    ctx = ToolContext(store, FAST, state=AgentStateStore(url))
    reader = AgentStateStore(url)  # what the mapper opens on the same database
    try:
        scene = store.latest().scene_id
        assert reader.active_missions("reinspect", scene) == []
        mid = _start(ctx, 2)
        got = reader.active_missions("reinspect", scene)
        pid = ctx.robot.mission(mid).proposal_id
        assert [(b.proposal_id, b.mission_id, b.kind, b.target_ids, b.scene_id) for b in got] == [
            (pid, mid, "reinspect", (2,), scene)
        ]
        assert reader.active_missions("reinspect", "another-scene") == []
        assert reader.active_missions("patrol", scene) == []
        _drive(ctx, mid)
        assert reader.active_missions("reinspect", scene) == []
        # a poller also asks for what ended a moment ago (on the tools' clock): a mission between two polls
        (ended,) = reader.active_missions("reinspect", scene, ended_within_s=1.0)
        assert (ended.proposal_id, ended.state, ended.active) == (pid, "arrived", False)
        with pytest.raises(ValueError):
            reader.active_missions("reinspect", scene, ended_within_s=-1.0)
    finally:
        reader.close()
        store.close()


def test_a_first_measurement_is_not_a_rise(room_store: SceneStore) -> None:
    """An object with no PSNR when the mission starts (its live instance was merged away and came back)
    and one after: ``first_measured``, no gain and no ``rose`` (it said True before)."""
    ctx = ToolContext(room_store, FAST)
    _republish_quality(room_store, 2, ObjectQuality(), fused_until=None)
    ctx.advance(0.5)
    mid = _start(ctx, 2)
    assert _status(ctx, mid).reinspect[0].targets[0].psnr_before_db is None
    _drive(ctx, mid)
    end = ctx.clock.now()
    _republish(room_store, 2, 24.0, 3, end + 0.2, fused_until=end + 0.2)
    ctx.advance(0.5)
    r = _status(ctx, mid).reinspect[0]
    t = r.targets[0]
    assert r.outcome == "measured" and t.psnr_after_db == pytest.approx(24.0)
    assert t.first_measured is True and t.rose is None and t.gain_db is None and t.window_rose is None
