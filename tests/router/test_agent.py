"""End to end through the tools: route, execute, stage, confirm; history carries references."""

from __future__ import annotations

from router_scenes import obj, room, room_objects

from router import Agent, GateStatus, Router, RouterInput
from scene_model import SceneStore
from tools import (
    CancelResult,
    FindObjectsResult,
    QualityReportResult,
    SearchConfig,
    ToolConfig,
    ToolContext,
)


def make_agent(store: SceneStore) -> Agent:
    ctx = ToolContext(store, ToolConfig(search=SearchConfig(embeddings=False)))
    return Agent(Router(tools=ctx), ctx)


def test_read_tool_runs_and_feeds_history(room_store: SceneStore) -> None:
    agent = make_agent(room_store)
    r = agent.handle(RouterInput(utterance="where is the lamp?"))
    assert r.decision.kind == "tool_call" and isinstance(r.effect, FindObjectsResult)
    assert r.effect.matches[0].object.id == 50
    assert agent.history("default")[-1].object_ids[0] == 50  # what "it" means next
    go = agent.handle(RouterInput(utterance="drive over to it"))
    assert go.decision.kind == "tool_call" and go.decision.arguments == {"object_id": 50}
    assert go.proposal is not None and go.proposal.status == "pending"
    assert agent.ctx.robot.missions() == []
    assert set(r.latency_ms) >= {"asr", "route", "validate", "execute", "total"}


def test_voice_yes_from_the_operator_releases_once(room_store: SceneStore) -> None:
    agent = make_agent(room_store)
    p = agent.handle(RouterInput(utterance="go to the sofa")).proposal
    assert p is not None
    refused = agent.handle(RouterInput(utterance="yes", role="viewer"))
    assert refused.decision.kind == "refuse" and agent.ctx.robot.missions() == []
    ok = agent.handle(RouterInput(utterance="yes, go ahead"))
    assert ok.gate is not None and ok.gate.status is GateStatus.EXECUTED
    assert len(agent.ctx.robot.missions()) == 1
    again = agent.handle(RouterInput(utterance="yes", pending_proposal_id=p.proposal_id))
    assert again.gate is not None and again.gate.status is GateStatus.DUPLICATE
    assert len(agent.ctx.robot.missions()) == 1


def test_no_declines_and_stop_cancels(room_store: SceneStore) -> None:
    agent = make_agent(room_store)
    agent.handle(RouterInput(utterance="inspect the television"))
    no = agent.handle(RouterInput(utterance="no"))
    assert no.gate is not None and no.gate.status is GateStatus.DECLINED
    agent.handle(RouterInput(utterance="approach the plant"))
    agent.handle(RouterInput(utterance="yes"))
    stop = agent.handle(RouterInput(utterance="stop!"))
    assert stop.decision.kind == "tool_call" and stop.decision.name == "cancel_mission"
    assert isinstance(stop.effect, CancelResult) and len(stop.effect.cancelled) == 1


def test_refusal_never_reaches_the_tools(room_store: SceneStore) -> None:
    agent = make_agent(room_store)
    r = agent.handle(RouterInput(utterance="go to 30, 40"))
    assert r.decision.kind == "refuse" and r.proposal is None
    assert agent.ctx.proposals.list() == []


def test_semantic_linking_through_find_objects(room_store: SceneStore) -> None:
    """A word the rules do not know ('greenery') links through the tools' search when enabled (no embeddings
    here: the annotation text is what matches)."""
    from router import RouterConfig

    ctx = ToolContext(room_store, ToolConfig(search=SearchConfig(embeddings=False)))
    agent = Agent(Router(RouterConfig(semantic_linking=True), tools=ctx), ctx)
    agent.handle(RouterInput(utterance="remember that the plant is our greenery corner"))
    r = agent.handle(RouterInput(utterance="drive to the greenery corner"))
    assert r.decision.kind == "tool_call" and r.decision.arguments == {"object_id": 70}
    plain = Router(tools=ctx).route(RouterInput(utterance="drive to the greenery corner"))
    assert plain.decision.kind == "clarify"


def test_replies_name_the_objects_the_tools_returned(room_store: SceneStore) -> None:
    agent = make_agent(room_store)
    r = agent.handle(RouterInput(utterance="where is the lamp?"))
    assert isinstance(r.effect, FindObjectsResult)
    first = r.effect.matches[0].object
    assert f"{first.label} {first.id}" in r.reply
    assert "?" not in r.reply
    q = agent.handle(RouterInput(utterance="which objects are poorly reconstructed?"))
    assert q.decision.kind == "tool_call" and q.decision.name == "quality_report"
    assert isinstance(q.effect, QualityReportResult)
    if q.effect.objects:
        worst = q.effect.objects[0].object
        assert f"{worst.label} {worst.id}" in q.reply
    else:
        assert "above the quality thresholds" in q.reply


def test_it_after_the_id_went_to_another_object_asks_back(room_store: SceneStore) -> None:
    """Direct mode, id reuse: "where is the lamp" names lamp 50; the lamp leaves the map and the mapper
    gives id 50 to a new vase. "focus the view on it" must not silently act on the vase."""
    agent = make_agent(room_store)
    found = agent.handle(RouterInput(utterance="where is the lamp?"))
    assert isinstance(found.effect, FindObjectsResult) and found.effect.matches[0].object.id == 50
    assert agent.history("default")[-1].scene_version == 1
    others = [o for o in room_objects() if o.id != 50]
    room_store.publish(room(2, others))
    vase = obj(50, "vase", (6.0, 1.0, 0.3), (0.2, 0.2, 0.4))
    vase = vase.model_copy(update={"first_seen": 3.0, "last_seen": 3.0})
    room_store.publish(room(3, [*others, vase]))
    r = agent.handle(RouterInput(utterance="now focus the view on it", scene_version=3))
    assert r.decision.kind == "clarify", r.decision  # "it" has no antecedent left: ask which object
    # the same words when the id still names the lamp (no reuse) focus the lamp
    agent2 = make_agent(room_store)
    agent2.handle(RouterInput(utterance="where is the vase?", scene_version=3))
    r2 = agent2.handle(RouterInput(utterance="now focus the view on it", scene_version=3))
    assert r2.decision.kind == "tool_call" and 50 in r2.decision.arguments.values(), r2.decision
