"""The LLM path's referent check: the post-validator compares the object id a model chose for a
referring expression with the resolver's answer (router/_referents.py). The model is a fake client
(httpx.MockTransport answering OpenAI chat completions with scripted decisions) on the hand-made
referring room: chairs 1 (red), 2 and 3 (black) at x = 2, 4, 6 seen from the robot at (4, 0.8)."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from router_scenes import referring_room

from router import LLMConfig, Router, RouterConfig, RouterInput
from router._linking import Linker
from router._llm import LLMRouter
from router._referents import Referent, check_referents
from router._validator import PostValidator
from scene_model import SceneModel


def _router(answers: list[dict[str, Any]], seen: list[dict[str, Any]] | None = None) -> Router:
    """A router in LLM mode whose model answers ``answers`` in turn (one JSON decision each)."""
    queue = list(answers)

    def handler(request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        if seen is not None:
            seen.append(body)
        decision = queue.pop(0)
        return httpx.Response(
            200,
            json={
                "id": "fake",
                "object": "chat.completion",
                "choices": [{"index": 0, "message": {"role": "assistant", "content": json.dumps(decision)}}],
            },
        )

    cfg = RouterConfig(mode="llm", llm=LLMConfig(base_url="http://llm.invalid/v1", max_retries=0))
    llm = LLMRouter(cfg.llm, client=httpx.Client(transport=httpx.MockTransport(handler)))
    return Router(cfg, llm=llm)


def _call(name: str, **arguments: Any) -> dict[str, Any]:
    return {"kind": "tool_call", "name": name, "arguments": arguments}


@pytest.fixture(scope="module")
def scene() -> SceneModel:
    return referring_room()


def test_a_wrong_id_for_a_unique_expression_is_repaired_and_reported(scene: SceneModel) -> None:
    r = _router([_call("highlight_objects", object_ids=[3], mode="set")])
    res = r.route(RouterInput(utterance="highlight the red chair"), scene=scene)
    assert res.stage == "llm"
    assert res.decision.kind == "tool_call"
    assert res.decision.arguments["object_ids"] == [1]  # type: ignore[union-attr]
    rep = [i for i in res.validation.repairs if i.field == "object_ids.0"]
    assert rep and rep[0].repaired and "object 1" in rep[0].reason and "not 3" in rep[0].reason
    assert res.validation.original is not None


def test_the_right_id_passes_unchanged(scene: SceneModel) -> None:
    r = _router([_call("set_viewpoint", object_id=2)])
    res = r.route(RouterInput(utterance="show me the second chair from the left"), scene=scene)
    assert res.decision.kind == "tool_call"
    assert res.decision.arguments == {"object_id": 2}  # type: ignore[union-attr]
    assert not [i for i in res.validation.repairs if i.field == "object_id"]


def test_a_model_pick_among_tied_candidates_becomes_a_clarification(scene: SceneModel) -> None:
    r = _router([_call("set_viewpoint", object_id=2)])
    res = r.route(RouterInput(utterance="show me the black chair"), scene=scene)
    assert res.decision.kind == "clarify"
    assert sorted(res.decision.candidates) == [2, 3]  # type: ignore[union-attr]
    assert res.decision.reason == "ambiguous_target"  # type: ignore[union-attr]
    assert res.validation.issues and res.validation.issues[0].field == "object_id"


def test_a_model_pick_for_a_missing_thing_names_what_is_not_there(scene: SceneModel) -> None:
    r = _router([_call("set_viewpoint", object_id=1)])
    res = r.route(RouterInput(utterance="show me the green chair"), scene=scene)
    assert res.decision.kind == "clarify"
    assert "green chair" in res.decision.question  # type: ignore[union-attr]
    assert res.decision.reason == "unknown_target"  # type: ignore[union-attr]


def test_an_object_of_another_class_is_repaired_to_the_named_one(scene: SceneModel) -> None:
    # the utterance names one class phrase, the model answered a table id
    r = _router([_call("set_viewpoint", object_id=10)])
    res = r.route(RouterInput(utterance="take me to the leftmost chair"), scene=scene)
    assert res.decision.kind == "tool_call"
    assert res.decision.arguments == {"object_id": 1}  # type: ignore[union-attr]


def test_explicit_ids_and_plural_lists_are_left_alone(scene: SceneModel) -> None:
    r = _router(
        [
            _call("set_viewpoint", object_id=3),
            _call("highlight_objects", object_ids=[2, 3], mode="set"),
        ]
    )
    res = r.route(RouterInput(utterance="show me object 3"), scene=scene)
    assert res.decision.arguments == {"object_id": 3}  # type: ignore[union-attr]
    res = r.route(RouterInput(utterance="highlight the black chairs"), scene=scene)
    assert res.decision.kind == "tool_call"
    assert sorted(res.decision.arguments["object_ids"]) == [2, 3]  # type: ignore[union-attr]


def test_the_rules_path_is_not_rechecked(scene: SceneModel) -> None:
    res = Router(RouterConfig()).route(RouterInput(utterance="highlight the red chair"), scene=scene)
    assert res.stage == "rules"
    assert res.decision.arguments["object_ids"] == [1]  # type: ignore[union-attr]


def test_check_referents_directly_two_fields(scene: SceneModel) -> None:
    """A two-object decision: each id is checked against the phrase of its own class."""
    from router._decisions import ToolCallDecision

    lk = Linker(scene)
    lk.resolve("the red chair")
    lk.resolve("the biggest table")
    refs: list[Referent] = list(lk.referents)
    d = ToolCallDecision(
        name="spatial_query", arguments={"relation": "distance", "target_id": 3, "second_id": 11}
    )
    out = check_referents(d, scene, refs)
    assert out.clarify is None
    assert out.arguments == {"relation": "distance", "target_id": 1, "second_id": 10}
    assert [i.field for i in out.repairs] == ["target_id", "second_id"]
    # through the validator the repaired call is then checked like any other
    dec, rep = PostValidator().validate(d, scene, referents=refs)
    assert dec.kind == "tool_call" and dec.arguments["target_id"] == 1  # type: ignore[union-attr]
    assert {i.field for i in rep.repairs} >= {"target_id", "second_id"}
