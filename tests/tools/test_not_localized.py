"""Robot goals are refused while the published Scene Model says the map is not localized: by the tools
(typed ``NotLocalizedError``), by the router's gate and agent (a refusal with the reason)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from router import Agent, ConfirmationGate, GateStatus, Router, RouterInput, ToolCallDecision
from scene_model import MapperStats, SceneStore
from tools import NotLocalizedError, ProposalResult, ToolContext, execute, revalidate_proposal

sys.path.insert(0, str(Path(__file__).parent))

from scene_fixture import scene


def _publish_not_localized(store: SceneStore, version: int) -> None:
    lost = MapperStats(frames=10, pose_source="none", localized=False, localization_state="not_localized")
    store.publish(scene(version).model_copy(update={"version": version, "mapper": lost}))


def test_robot_goals_refused_while_not_localized(ctx: ToolContext, room_store: SceneStore) -> None:
    _publish_not_localized(room_store, 3)
    for name, args in (
        ("navigate_to", {"object_id": 1}),
        ("navigate_to", {"point": [2.0, 2.0, 0.0]}),
        ("start_mission", {"mission": "inspect", "target_ids": [1]}),
    ):
        with pytest.raises(NotLocalizedError) as e:
            execute(ctx, name, args)
        assert e.value.code == "not_localized" and "not localized" in e.value.reason
        assert e.value.to_payload()["error"] == "not_localized"
    assert ctx.proposals.list() == []
    # reads still work: the map itself is kept
    assert execute(ctx, "list_objects", {}) is not None


def test_gate_revalidation_sees_the_outage(ctx: ToolContext, room_store: SceneStore) -> None:
    r = execute(ctx, "navigate_to", {"object_id": 1})
    assert isinstance(r, ProposalResult)
    _publish_not_localized(room_store, 3)
    with pytest.raises(NotLocalizedError):
        revalidate_proposal(ctx, r.proposal.proposal_id)
    assert ctx.proposals.get(r.proposal.proposal_id).status == "pending"  # left unchanged


def test_gate_refuses_with_the_reason_while_not_localized(ctx: ToolContext, room_store: SceneStore) -> None:
    """The router's gate turns the tools' refusal into a typed refusal (policy ``not_localized``, the
    reason naming the state), not a generic clarification; nothing is staged or sent."""
    gate = ConfirmationGate(ctx)
    staged = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 1}))
    assert staged.status is GateStatus.PROPOSED and staged.proposal_id is not None
    _publish_not_localized(room_store, 3)
    out = gate.propose(ToolCallDecision(name="navigate_to", arguments={"object_id": 4}))
    assert out.status is GateStatus.REFUSED and out.clarify is None and out.refuse is not None
    assert out.refuse.policy == "not_localized"
    assert "not localized" in out.refuse.reason and "not_localized" in out.refuse.reason
    assert "not localized" in out.message
    # the proposal staged before the outage: refused at acceptance, declined, no goal sent
    acc = gate.accept(staged.proposal_id, role="operator")
    assert acc.status is GateStatus.REFUSED and acc.refuse is not None
    assert acc.refuse.policy == "not_localized" and "nothing was sent" in acc.message
    assert ctx.proposals.get(staged.proposal_id).status == "declined"
    assert ctx.robot.missions() == []
    assert [p.proposal_id for p in ctx.proposals.list()] == [staged.proposal_id]


def test_agent_reply_names_the_outage(ctx: ToolContext, room_store: SceneStore) -> None:
    """What the operator reads (push-to-talk, ``cogreal ask``) is the refusal with its reason."""
    _publish_not_localized(room_store, 3)
    res = Agent(Router(tools=ctx), ctx).handle(
        RouterInput(utterance="go to the table", session_id="s1", role="operator")
    )
    assert res.gate is not None and res.gate.status is GateStatus.REFUSED
    assert res.gate.refuse is not None and res.gate.refuse.policy == "not_localized"
    assert "not localized" in res.reply and res.proposal is None
    assert ctx.proposals.list() == [] and ctx.robot.missions() == []
