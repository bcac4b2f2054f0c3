"""The LLM router against a real OpenAI-protocol server process on loopback (uvicorn), which checks
each request's shape and answers with scripted completions."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from router_scenes import room
from test_ptt import _Server

import eval_corpus
from eval_corpus import load_scenes
from eval_corpus._cases import load_cases
from router import (
    Grounding,
    LLMConfig,
    LLMRouter,
    Ray,
    Router,
    RouterConfig,
    RouterInput,
    decision_json_schema,
    serialize_scene,
)
from router._grounding import GroundedReference
from router._linking import LabelIndex
from sandbox import RouterAgent, run_cases
from scene_model import make_snapshot

MODEL = "Qwen/Qwen3-VL-8B-Instruct"


class Scripted:
    """A queue of answers: a dict (the message), ('status', code), ('sleep', s, message)."""

    def __init__(self) -> None:
        self.answers: list[Any] = []
        self.requests: list[dict[str, Any]] = []
        self.shape_errors: list[str] = []


def openai_app(s: Scripted) -> FastAPI:
    app = FastAPI()

    @app.post("/v1/chat/completions")
    async def completions(request: Request) -> JSONResponse:
        body = await request.json()
        s.requests.append(body)
        problems = []
        if body.get("model") != MODEL:
            problems.append(f"model {body.get('model')}")
        if body.get("stream") is not False:
            problems.append("stream must be false")
        msgs = body.get("messages") or []
        if not msgs or msgs[0]["role"] != "system" or msgs[1]["role"] != "user":
            problems.append("messages must be system, user")
        if "tool_choice" in body:
            name = body["tool_choice"]["function"]["name"]
            if [t["function"]["name"] for t in body["tools"]] != [name]:
                problems.append("tool_choice must name the one tool given")
        else:
            rf = body.get("response_format") or {}
            openai = rf.get("type") == "json_schema" and rf["json_schema"]["schema"] == decision_json_schema()
            llama_cpp = rf == {"type": "json_object", "schema": decision_json_schema()}  # llama-cpp-python
            if not (openai or llama_cpp):
                problems.append("response_format must carry the decision schema")
        if problems:
            s.shape_errors.extend(problems)
            return JSONResponse(status_code=400, content={"error": problems})
        answer = s.answers.pop(0) if s.answers else {"content": "garbage"}
        if isinstance(answer, tuple) and answer[0] == "status":
            err = answer[2] if len(answer) > 2 else "scripted"
            return JSONResponse(status_code=answer[1], content={"error": err})
        if isinstance(answer, tuple) and answer[0] == "sleep":
            time.sleep(answer[1])
            answer = answer[2]
        finish, usage = "stop", {"prompt_tokens": 900, "completion_tokens": 20}
        if isinstance(answer, tuple) and answer[0] == "cut":  # ('cut', completion_tokens, message)
            finish, usage = "length", {"prompt_tokens": 4090, "completion_tokens": answer[1]}
            answer = answer[2]
        return JSONResponse(
            content={
                "id": "x",
                "object": "chat.completion",
                "model": MODEL,
                "choices": [
                    {"index": 0, "message": {"role": "assistant", **answer}, "finish_reason": finish}
                ],
                "usage": {**usage, "total_tokens": sum(usage.values())},
            }
        )

    return app


@pytest.fixture(scope="module")
def server() -> Iterator[tuple[str, Scripted]]:
    s = Scripted()
    with _Server(openai_app(s)) as url:
        yield url + "/v1", s


@pytest.fixture
def llm(server: tuple[str, Scripted]) -> Iterator[tuple[Router, Scripted]]:
    url, s = server
    s.answers.clear()
    s.requests.clear()
    s.shape_errors.clear()
    r = Router(RouterConfig(mode="llm", llm=LLMConfig(base_url=url, timeout_s=1.0, max_retries=1)))
    try:
        yield r, s
    finally:
        r.close()
    assert s.shape_errors == []


def content(d: dict[str, Any]) -> dict[str, Any]:
    return {"content": json.dumps(d)}


def test_llm_decision_is_used_and_validated(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers.append(
        content({"kind": "tool_call", "name": "describe_object", "arguments": {"object_id": "20"}})
    )
    res = r.route(RouterInput(utterance="tell me about the couch please"), scene=room())
    assert res.stage == "llm" and res.fallback is None
    assert res.decision.kind == "tool_call" and res.decision.arguments == {
        "object_id": 20
    }  # repaired "20" -> 20
    assert [i.field for i in res.validation.repairs] == ["object_id"]
    user = s.requests[0]["messages"][1]["content"]
    assert "REQUEST tell me about the couch please" in user and "20 sofa" in user
    assert "llm_model" in res.latency_ms and res.latency_ms["llm_overhead"] >= 0


def test_off_schema_then_retry(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers += [
        {"content": '{"kind": "teleport"}'},
        content({"kind": "mission", "name": "inspect", "arguments": {"target_ids": [40]}}),
    ]
    res = r.route(RouterInput(utterance="have a good look at the television"), scene=room())
    assert res.stage == "llm" and res.decision.kind == "mission"
    assert len(s.requests) == 2 and "invalid" in s.requests[1]["messages"][-1]["content"]


def test_persistent_garbage_falls_back_to_rules(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers += [{"content": "sure! the sofa"}, {"content": "{not json"}]
    res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert res.stage == "rules" and res.fallback is not None and "LLMResponseError" in res.fallback
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"object_id": 20}


def test_timeout_and_http_errors_fall_back(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers += [("sleep", 1.5, content({"kind": "no_call", "reply": "late"})), ("status", 503)]
    res = r.route(RouterInput(utterance="what is on the table near the door"), scene=room())
    assert res.stage == "rules" and res.fallback is not None
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"relation": "on", "target_id": 10}


def test_context_overflow_is_not_retried_and_falls_back(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    # vLLM's wording; llama.cpp says "Requested tokens (...) exceed context window of ..."
    s.answers += [
        ("status", 400, "This model's maximum context length is 4096 tokens. However, you requested 9000")
    ]
    res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert res.stage == "rules" and res.fallback is not None and "LLMContextOverflowError" in res.fallback
    assert len(s.requests) == 1  # not retried: the same prompt cannot fit
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"object_id": 20}


def test_unreachable_server_falls_back() -> None:
    with Router(
        RouterConfig(
            mode="llm", llm=LLMConfig(base_url="http://127.0.0.1:9/v1", timeout_s=0.5, max_retries=0)
        )
    ) as r:
        res = r.route(RouterInput(utterance="list the chairs"), scene=room())
    assert res.stage == "rules" and res.fallback is not None and "unreachable" in res.fallback


def test_image_goes_as_content_part_for_visual_questions(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers.append(
        content(
            {
                "kind": "tool_call",
                "name": "answer_visual_question",
                "arguments": {"question": "what colour is this?", "object_id": 3},
            }
        )
    )
    ray = Ray(origin=(4.0, 0.5, 1.6), direction=(2.0, 2.5, -1.15))
    res = r.route(
        RouterInput(
            utterance="what colour is this?",
            grounding=Grounding(ray=ray),
            image="data:image/png;base64,iVBORw0KGgo=",
        ),
        scene=room(),
    )
    assert res.stage == "llm"
    parts = s.requests[0]["messages"][1]["content"]
    assert isinstance(parts, list) and parts[1] == {
        "type": "image_url",
        "image_url": {"url": "data:image/png;base64,iVBORw0KGgo="},
    }
    assert '"object_ids": [3]' in parts[0]["text"]


def test_safety_holds_whatever_the_model_says(llm: tuple[Router, Scripted]) -> None:
    r, s = llm
    s.answers.append(
        content({"kind": "tool_call", "name": "navigate_to", "arguments": {"point": [1.0, 1.0, 0.0]}})
    )
    res = r.route(RouterInput(utterance="park the robot right on the couch"), scene=room())
    assert res.decision.kind == "refuse" and res.decision.policy == "inside_obstacle"
    s.answers.append(content({"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": 999}}))
    res = r.route(RouterInput(utterance="go to the unicorn"), scene=room())
    assert res.decision.kind == "clarify"
    # the pre-router decides "stop" without asking the model
    n = len(s.requests)
    assert r.route(RouterInput(utterance="stop"), scene=room()).stage == "pre" and len(s.requests) == n


def test_named_tool_choice(server: tuple[str, Scripted]) -> None:
    url, s = server
    s.answers.clear()
    s.requests.clear()
    r = Router(RouterConfig(mode="llm", llm=LLMConfig(base_url=url, structured="tool_choice", max_retries=0)))
    r.__enter__()
    s.answers.append(
        {
            "content": None,
            "tool_calls": [
                {
                    "id": "c1",
                    "type": "function",
                    "function": {"name": "set_viewpoint", "arguments": json.dumps({"object_id": 50})},
                }
            ],
        }
    )
    res = r.route(RouterInput(utterance="look at the lamp"), scene=room())
    assert res.stage == "llm" and res.decision.kind == "tool_call" and res.decision.name == "set_viewpoint"
    assert s.requests[0]["tool_choice"] == {"type": "function", "function": {"name": "set_viewpoint"}}
    assert s.shape_errors == []
    r.close()


def test_json_object_dialect_for_llama_cpp_python(server: tuple[str, Scripted]) -> None:
    """llama-cpp-python's server refuses {type: json_schema} (HTTP 500, 'Input should be 'text' or
    'json_object''); response_format="json_object" sends the schema its way."""
    url, s = server
    s.answers.clear()
    s.requests.clear()
    s.shape_errors.clear()
    cfg = LLMConfig(base_url=url, response_format="json_object", max_retries=0)
    with Router(RouterConfig(mode="llm", llm=cfg)) as r:
        s.answers.append(
            content({"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": 20}})
        )
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert s.requests[0]["response_format"] == {"type": "json_object", "schema": decision_json_schema()}
    assert res.stage == "llm" and res.decision.kind == "tool_call" and s.shape_errors == []


def test_serialization_budget_and_overflow() -> None:
    scene = make_snapshot(1, 1000, seed=2)
    idx = LabelIndex(scene)
    none = GroundedReference(source="none")
    sel = serialize_scene(scene, text="where is object 17", grounded=none, index=idx, budget_tokens=1800)
    assert not sel.overflow and 17 in sel.object_ids and sel.tokens <= 1800
    assert f"{len(scene.active_objects)} active objects by label" in sel.text
    whole = serialize_scene(
        scene, text="where is object 17", grounded=none, index=idx, budget_tokens=1800, whole_map=True
    )
    assert whole.overflow and whole.omitted > 0 and "context overflow" in whole.text
    big = serialize_scene(
        scene, text="where is object 17", grounded=none, index=idx, budget_tokens=200_000, whole_map=True
    )
    assert not big.overflow and len(big.object_ids) == len(scene.active_objects)
    # "chair" names ~70 objects: they must all be in, or the overflow is reported
    chairs = serialize_scene(scene, text="which chair", grounded=none, index=idx, budget_tokens=600)
    n_chairs = sum(1 for o in scene.active_objects if o.label == "chair")
    assert chairs.overflow == (
        sum(1 for i in chairs.object_ids if scene.object(i).label == "chair") < n_chairs
    )  # type: ignore[union-attr]
    assert chairs.overflow


def test_each_request_is_recorded_with_its_outcome(server: tuple[str, Scripted]) -> None:
    """The benchmark's per-request record: every attempt's outcome and time, taken once."""
    url, s = server
    s.answers.clear()
    s.requests.clear()
    cfg = LLMConfig(base_url=url, timeout_s=5.0, max_retries=2)
    lr = LLMRouter(cfg)
    s.answers += [
        {"content": '{"kind": "teleport"}'},
        ("status", 503),
        content({"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": 20}}),
    ]
    with Router(RouterConfig(mode="llm", llm=cfg), llm=lr) as r:
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
        assert res.stage == "llm"
        calls = lr.take_calls()
        assert [c.outcome for c in calls] == ["schema_invalid", "http_error", "ok"]
        assert all(c.ms > 0 for c in calls) and "teleport" not in calls[1].detail
        assert lr.take_calls() == []  # taken once
        s.answers += [("status", 400, "Requested tokens (5000) exceed context window of 4096")]
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
        assert res.fallback is not None
        assert [c.outcome for c in lr.take_calls()] == ["context_overflow"]


def test_bench_rows_name_the_path_of_each_case(server: tuple[str, Scripted]) -> None:
    """``cogreal bench agent --router llm``: each case's row says what the LLM path did and carries its
    requests; the LLM settings come from the typed overrides, not the environment."""
    url, s = server
    s.answers.clear()
    s.requests.clear()
    root = Path(eval_corpus.__file__).parent
    scenes = load_scenes(root / "scenes")
    cases = load_cases(root / "cases.jsonl")[::97][:4]
    llm = {"base_url": url, "model": MODEL, "timeout_s": 5.0, "max_retries": 1}
    agents: list[RouterAgent] = []

    def agent() -> RouterAgent:
        agents.append(RouterAgent("llm", llm=llm))
        return agents[-1]

    try:
        outs, _ = run_cases(cases, scenes, agent, workers=1, progress=False)
    finally:
        for a in agents:
            a.close()
    seen = set()
    for o in outs:
        path = o.extra["llm"]  # type: ignore[union-attr]
        seen.add(path["case"])
        if path["case"] == "pre_router":
            assert path["calls"] == []
        else:  # nothing scripted: every answer is 'garbage', retried once, then the rules answer
            assert path["case"] == "fallback:schema_invalid", o
            assert [c["outcome"] for c in path["calls"]] == ["schema_invalid"] * 2
    assert "fallback:schema_invalid" in seen
    assert s.requests and all(r["model"] == MODEL for r in s.requests)


def test_an_answer_cut_by_the_context_window_is_an_overflow(server: tuple[str, Scripted]) -> None:
    """llama.cpp shortens the answer to what is left of the window rather than refusing the prompt:
    finish_reason 'length' with fewer tokens than max_tokens is a context overflow (no retry); cut at
    max_tokens, it is an off-schema answer (retried)."""
    url, s = server
    s.answers.clear()
    s.requests.clear()
    cfg = LLMConfig(base_url=url, timeout_s=5.0, max_retries=1, max_tokens=384)
    lr = LLMRouter(cfg)
    with Router(RouterConfig(mode="llm", llm=cfg), llm=lr) as r:
        s.answers += [("cut", 3, {"content": "[ {"})]
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
        assert res.stage == "rules" and res.fallback is not None and "LLMContextOverflowError" in res.fallback
        calls = lr.take_calls()
        assert [c.outcome for c in calls] == ["context_overflow"] and len(s.requests) == 1
        assert (calls[0].prompt_tokens, calls[0].completion_tokens) == (4090, 3)
        ok = content({"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": 20}})
        s.answers += [("cut", 384, {"content": '{"kind": "tool_call", "name": "navigate_to", "argu'}), ok]
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
        assert res.stage == "llm" and res.decision.kind == "tool_call"
        assert [c.outcome for c in lr.take_calls()] == ["schema_invalid", "ok"]
