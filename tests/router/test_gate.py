"""The confirmation gate against a real SQLite store and the tools' ToolContext + simulated robot."""

from __future__ import annotations

import threading

import pytest
from router_scenes import obj, room, room_objects

import tools
from router import (
    ClarifyReason,
    ConfirmationGate,
    GateStatus,
    MissionDecision,
    ToolCallDecision,
    UnknownProposalError,
)
from scene_model import MergeEvent, ObjectStatus, SceneStore
from tools import ToolContext


@pytest.fixture
def ctx(room_store: SceneStore) -> ToolContext:
    return ToolContext(room_store)


@pytest.fixture
def gate(ctx: ToolContext) -> ConfirmationGate:
    return ConfirmationGate(ctx)


def _missions(ctx: ToolContext) -> int:
    return len(ctx.robot.missions())


def test_propose_never_moves(gate: ConfirmationGate, ctx: ToolContext) -> None:
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20}))
    assert out.status is GateStatus.PROPOSED
    assert out.proposal is not None and out.proposal.status == "pending"
    assert out.proposal.scene_version == 1
    assert out.proposal.expires_at > out.proposal.created_at
    assert len(out.proposal.waypoints) == 1
    assert _missions(ctx) == 0
    ctx.advance(5.0)
    assert _missions(ctx) == 0 and not ctx.robot.state().moving


def test_accept_sends_exactly_one_goal(gate: ConfirmationGate, ctx: ToolContext) -> None:
    pid = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20})).proposal_id
    assert pid is not None
    first = gate.accept(pid, role="operator")
    assert first.status is GateStatus.EXECUTED
    assert first.mission is not None and first.goals_sent == 1
    second = gate.accept(pid, role="operator")
    assert second.status is GateStatus.DUPLICATE
    assert _missions(ctx) == 1


def test_concurrent_acceptance_sends_one_goal(gate: ConfirmationGate, ctx: ToolContext) -> None:
    pid = gate.propose(MissionDecision(name="approach", arguments={"target_ids": [11]})).proposal_id
    assert pid is not None
    results = []
    threads = [
        threading.Thread(target=lambda: results.append(gate.accept(pid, role="operator"))) for _ in range(8)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    statuses = sorted(r.status.value for r in results)
    assert statuses.count("executed") == 1 and statuses.count("duplicate") == 7
    assert _missions(ctx) == 1


def test_only_the_operator_accepts(gate: ConfirmationGate, ctx: ToolContext) -> None:
    pid = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20})).proposal_id
    assert pid is not None
    for role in ("observer", "agent"):
        out = gate.accept(pid, role=role)
        assert (
            out.status is GateStatus.REFUSED
            and out.refuse is not None
            and out.refuse.policy == "not_operator"
        )
        assert gate.decline(pid, role=role).status is GateStatus.REFUSED
    assert _missions(ctx) == 0
    assert gate.accept(pid, role="operator").status is GateStatus.EXECUTED


def test_expired_is_refused(gate: ConfirmationGate, ctx: ToolContext) -> None:
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20}))
    assert out.proposal is not None
    late = gate.accept(out.proposal.proposal_id, role="operator", now=out.proposal.expires_at + 1)
    assert late.status is GateStatus.REFUSED and late.refuse is not None and late.refuse.policy == "expired"
    assert _missions(ctx) == 0


def test_declined_is_never_sent(gate: ConfirmationGate, ctx: ToolContext) -> None:
    pid = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20})).proposal_id
    assert pid is not None
    assert gate.decline(pid, role="operator").status is GateStatus.DECLINED
    assert gate.accept(pid, role="operator").status is GateStatus.REFUSED
    assert _missions(ctx) == 0


def test_unknown_proposal(gate: ConfirmationGate) -> None:
    with pytest.raises(UnknownProposalError) as e:
        gate.accept("p999", role="operator")
    assert e.value.field == "proposal_id"
    # one class: the router's name is the tools' error, with its HTTP status and payload
    assert UnknownProposalError is tools.UnknownProposalError
    assert e.value.http_status == 404 and e.value.to_payload()["error"] == "unknown_proposal"


def test_merge_after_proposal_redirects_to_survivor(
    gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore
) -> None:
    """Chair 2 is absorbed into chair 3 after the proposal: the gate sends the goal for 3 and says so."""
    out = gate.propose(MissionDecision(name="approach", arguments={"target_ids": [2]}))
    assert out.proposal is not None
    objs = [
        o.model_copy(update={"status": ObjectStatus.ABSORBED}) if o.id == 2 else o for o in room_objects()
    ]
    v2 = room(2, objs).model_copy(
        update={"merges": (MergeEvent(absorbed_id=2, survivor_id=3, version=2, evidence=0.9),)}
    )
    room_store.publish(v2)
    done = gate.accept(out.proposal.proposal_id, role="operator")
    assert done.status is GateStatus.EXECUTED
    assert [(r.from_id, r.to_id) for r in done.redirects] == [(2, 3)]
    assert "merged into 3" in done.message
    assert done.proposal is not None and done.proposal.scene_version == 2
    assert done.proposal.targets[0].resolved_id == 3
    # the goal faces chair 3 now, not chair 2
    g = done.mission.waypoints[0].pose if done.mission else None
    assert g is not None
    c3 = room().object(3)
    assert c3 is not None
    assert abs(((g.x - c3.centroid[0]) ** 2 + (g.y - c3.centroid[1]) ** 2) ** 0.5 - 1.2 - 0.25) < 0.15


def test_removed_target_is_reasked(gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore) -> None:
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 70}))
    assert out.proposal is not None
    objs = [
        o.model_copy(update={"status": ObjectStatus.REMOVED}) if o.id == 70 else o for o in room_objects()
    ]
    room_store.publish(room(2, objs))
    res = gate.accept(out.proposal.proposal_id, role="operator")
    assert res.status is GateStatus.REASK
    assert res.clarify is not None and res.clarify.reason in (
        ClarifyReason.STALE_TARGET,
        ClarifyReason.UNKNOWN_TARGET,
    )
    assert _missions(ctx) == 0
    assert gate.accept(out.proposal.proposal_id, role="operator").status is GateStatus.REFUSED


def test_goal_now_inside_obstacle_is_reasked(
    gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore
) -> None:
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"point": [5.0, 2.0, 0.0]}))
    assert out.status is GateStatus.PROPOSED and out.proposal is not None
    room_store.publish(room(2, [*room_objects(), obj(90, "box", (5.0, 2.0, 0.3), (0.6, 0.6, 0.6))]))
    res = gate.accept(out.proposal.proposal_id, role="operator")
    assert res.status is GateStatus.REASK and res.clarify is not None
    assert res.clarify.reason is ClarifyReason.INVALID_GOAL
    assert _missions(ctx) == 0


def test_goal_outside_map_refused_at_proposal(gate: ConfirmationGate, ctx: ToolContext) -> None:
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"point": [20.0, 2.0, 0.0]}))
    assert out.status is GateStatus.REFUSED and out.refuse is not None and out.refuse.policy == "outside_map"
    assert gate.pending() == []


def _with(objs: list, oid: int, **update: object) -> list:
    return [o.model_copy(update=update) if o.id == oid else o for o in objs]


def test_id_reused_after_removal_is_reasked(
    gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore
) -> None:
    """The plant 70 is removed after the proposal and its id given to a new object elsewhere: the
    operator's yes was to the plant, so nothing is sent (the old gate drove to the new object 70)."""
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 70}))
    assert out.proposal is not None
    room_store.publish(room(2, _with(room_objects(), 70, status=ObjectStatus.REMOVED)))
    new = obj(70, "box", (5.0, 1.5, 0.2), (0.4, 0.4, 0.4)).model_copy(
        update={"first_seen": 3.0, "last_seen": 3.0}
    )
    room_store.publish(room(3, [*(o for o in room_objects() if o.id != 70), new]))
    res = gate.accept(out.proposal.proposal_id, role="operator")
    assert res.status is GateStatus.REASK and res.clarify is not None
    assert res.clarify.reason is ClarifyReason.STALE_TARGET
    assert "not the plant you were shown" in res.clarify.question
    assert _missions(ctx) == 0
    # a patrol names its targets by index
    out2 = gate.propose(MissionDecision(name="patrol", arguments={"target_ids": [1, 3]}))
    assert out2.proposal is not None
    reused = obj(3, "lamp", (6.0, 2.0, 0.4), (0.3, 0.3, 0.8)).model_copy(
        update={"first_seen": 4.0, "last_seen": 4.0}
    )
    room_store.publish(room(4, [*(o for o in room_objects() if o.id not in (3, 70)), new, reused]))
    res2 = gate.accept(out2.proposal.proposal_id, role="operator")
    assert res2.status is GateStatus.REASK and _missions(ctx) == 0


def test_relabelled_target_is_reasked_and_an_unchanged_one_is_sent(
    gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore
) -> None:
    """The operator agreed to "the plant 70"; the map then calls 70 a lamp: confirm again. A target
    that only moved a little (same label, same identity) is re-planned and sent."""
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 70}))
    keep = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20}), session_id="b")
    assert out.proposal is not None and keep.proposal is not None
    objs = _with(_with(room_objects(), 70, label="lamp"), 20, last_seen=2.0, coverage=0.9)
    room_store.publish(room(2, objs))
    res = gate.accept(out.proposal.proposal_id, role="operator")
    assert res.status is GateStatus.REASK and res.clarify is not None
    assert "relabelled from plant to lamp" in res.clarify.question
    assert _missions(ctx) == 0
    sent = gate.accept(keep.proposal.proposal_id, role="operator")
    assert sent.status is GateStatus.EXECUTED and _missions(ctx) == 1


def test_a_proposal_whose_version_was_compacted_away_is_reasked(
    gate: ConfirmationGate, ctx: ToolContext, room_store: SceneStore
) -> None:
    """What the operator was shown can no longer be read back: ask again rather than guess."""
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 20}))
    assert out.proposal is not None
    room_store.publish(room(2))
    room_store.publish(room(3))
    room_store.compact(keep_last=1)
    res = gate.accept(out.proposal.proposal_id, role="operator")
    assert res.status is GateStatus.REASK and res.clarify is not None
    assert "no longer stored" in res.clarify.question
    assert _missions(ctx) == 0
