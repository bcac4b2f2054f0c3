"""The LLM router's whole path against a real local model server: ``llama_cpp.server`` serving the
270M Gemma 3 GGUF from PyPI (tests/router/llama_server.py). The model's routing is poor at 270M; what
is checked is the path: the request the router sends is accepted, the schema-constrained answer parses
and goes through the post-validator, a named tool_choice comes back as that tool's call, a truncated
answer is retried and then falls back to the rules, a context overflow falls back at once, a timeout
falls back."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from llama_server import MODEL_ALIAS, available, llama_server
from router_scenes import room

from router import LLMConfig, LLMRouter, Router, RouterConfig, RouterInput
from router._decisions import decision_json_schema

pytestmark = [
    pytest.mark.skipif(available() is not None, reason=str(available())),
    pytest.mark.slow,
    # a stalled model call fails its test only (the suite's default thread method would end the run)
    pytest.mark.timeout(900, method="signal"),
]
WARMUP_S = 100.0
CALL_TIMEOUT_S: dict[str, float] = {}  # set by the warm-up: 3x its duration, at least 60 s


def _warm_up(url: str) -> None:
    """One whole routed call, as the tests make them (llama.cpp then keeps the system prompt's KV as
    the shared prefix of every later prompt). Its duration sets the tests' call timeout (3x, at least
    60 s). A server that cannot answer it in WARMUP_S (a machine loaded far beyond its cores) makes
    the module skip, naming the load: that is the environment, not the path."""
    cfg = LLMConfig(base_url=url, model=MODEL_ALIAS, timeout_s=WARMUP_S, max_retries=0,
                    response_format="json_object")  # fmt: skip
    t0 = time.perf_counter()
    with Router(RouterConfig(mode="llm", llm=cfg)) as r:
        res = r.route(RouterInput(utterance="list the chairs"), scene=room())
    took = time.perf_counter() - t0
    if res.fallback is not None and "LLMTimeoutError" in res.fallback:
        pytest.skip(
            f"llama_cpp.server did not answer a routed call within {WARMUP_S:.0f} s "
            f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores): the path is not tested now"
        )
    CALL_TIMEOUT_S["s"] = max(60.0, 3 * took)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    log = Path(tmp_path_factory.mktemp("llama")) / "server.log"
    with llama_server(log=log) as url:
        _warm_up(url)
        yield url


@pytest.fixture(scope="module")
def small_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A server with a 512-token window: the router's prompt does not fit."""
    log = Path(tmp_path_factory.mktemp("llama_small")) / "server.log"
    with llama_server(n_ctx=512, log=log) as url:
        yield url


def _router(url: str, sent: list[dict[str, Any]], **llm: Any) -> Router:
    # llama-cpp-python's server takes the schema as {type: json_object, schema} (it refuses json_schema)
    opts = {
        "timeout_s": CALL_TIMEOUT_S.get("s", 120.0),
        "max_tokens": 384,
        "response_format": "json_object",
        **llm,
    }
    cfg = LLMConfig(base_url=url, model=MODEL_ALIAS, **opts)

    def record(request: httpx.Request) -> None:
        sent.append(json.loads(request.content))

    client = httpx.Client(timeout=cfg.timeout_s, event_hooks={"request": [record]})
    return Router(RouterConfig(mode="llm", llm=cfg), llm=LLMRouter(cfg, client=client))


def test_json_schema_path_parses_and_validates(server: str) -> None:
    sent: list[dict[str, Any]] = []
    with _router(server, sent, max_retries=1) as r:
        res = r.route(RouterInput(utterance="list the chairs"), scene=room())
    body = sent[0]
    assert body["response_format"] == {"type": "json_object", "schema": decision_json_schema()}
    assert body["stream"] is False
    assert [m["role"] for m in body["messages"]] == ["system", "user"]
    # the server took the request (no HTTP error, no timeout): the schema went in as a grammar
    assert res.fallback is None or "LLMResponseError" in res.fallback, res.fallback
    if res.stage == "llm":  # a grammar-constrained, parsed decision
        assert res.decision.kind in ("tool_call", "mission", "clarify", "refuse", "no_call", "confirm")
        assert res.latency_ms["llm_model"] > 0
        if res.decision.kind in ("tool_call", "mission"):  # what the model chose went through the validator
            assert res.validation is not None
    else:  # the 270M model's answer did not fit the decision model (e.g. cut at max_tokens): retried, reported
        assert len(sent) == 2 and "invalid" in sent[1]["messages"][-1]["content"]


def test_named_tool_choice_returns_that_tool(server: str) -> None:
    sent: list[dict[str, Any]] = []
    with _router(server, sent, structured="tool_choice", max_retries=1) as r:
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    body = sent[0]
    assert body["tool_choice"] == {"type": "function", "function": {"name": "navigate_to"}}
    assert [t["function"]["name"] for t in body["tools"]] == ["navigate_to"]
    if res.stage == "llm":
        assert res.decision.kind in ("tool_call", "refuse", "clarify")
    else:  # the server's answer did not carry the named call: reported, the rules decided
        assert res.fallback is not None and "LLMResponseError" in res.fallback
        assert res.decision.kind == "tool_call" and res.decision.name == "navigate_to"  # type: ignore[union-attr]


def test_truncated_answers_are_retried_then_fall_back(server: str) -> None:
    sent: list[dict[str, Any]] = []
    with _router(server, sent, max_tokens=16, max_retries=1) as r:
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert len(sent) == 2  # one retry, with the error fed back
    assert "invalid" in sent[1]["messages"][-1]["content"]
    assert res.stage == "rules" and res.fallback is not None and "LLMResponseError" in res.fallback
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"object_id": 20}


def test_context_overflow_falls_back_at_once(small_server: str) -> None:
    sent: list[dict[str, Any]] = []
    with _router(small_server, sent, max_retries=2) as r:
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert res.stage == "rules" and res.fallback is not None
    assert "LLMContextOverflowError" in res.fallback, res.fallback
    assert len(sent) == 1
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"object_id": 20}


def test_timeout_falls_back(server: str) -> None:
    sent: list[dict[str, Any]] = []
    with _router(server, sent, timeout_s=0.05, max_retries=0) as r:
        res = r.route(RouterInput(utterance="go to the sofa"), scene=room())
    assert res.stage == "rules" and res.fallback is not None and "LLMTimeoutError" in res.fallback
    assert res.decision.kind == "tool_call" and res.decision.arguments == {"object_id": 20}
