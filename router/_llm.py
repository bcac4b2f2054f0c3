"""The LLM router: OpenAI-compatible chat completions over httpx (vLLM, llama.cpp server, Ollama).

Non-streaming. The answer is constrained to the decision schema with ``response_format:
{type: json_schema}`` or, in ``tool_choice`` mode, to one tool's argument schema with a named
``tool_choice`` once the rules picked the tool. Visual questions carry the viewport image as an
``image_url`` content part. The scene goes in as a compact serialization under a token budget
(``_serialize``). Timeouts and off-schema answers are retried a bounded number of times, then raised
as ``LLMError`` so that ``Router`` falls back to the rules and reports it.
"""

from __future__ import annotations

import json
import re
import time
from collections import deque
from functools import lru_cache
from importlib import resources
from typing import Any, Literal

import httpx
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from scene_model import SceneModel

from ._config import LLMConfig
from ._decisions import Decision, ToolCallDecision, decision_json_schema, parse_decision
from ._errors import LLMContextOverflowError, LLMError, LLMResponseError, LLMTimeoutError, RouterRuntimeError
from ._grounding import GroundedReference
from ._inputs import RouterInput
from ._lexicon import normalize
from ._linking import Linker
from ._serialize import SceneContext, serialize_scene

# what vLLM, llama.cpp (server and llama-cpp-python) and OpenAI answer for a prompt over the context window
_OVERFLOW = re.compile(
    r"context length|context window|maximum context|exceed(?:s|ed)? (?:the )?context|too many tokens|n_ctx|"
    r"prompt is too long|input is too long|context_length_exceeded",
    re.I,
)

_VISUAL_HINT = re.compile(
    r"\b(?:colou?r|look(?:s)? like|see|visible|written|read|open|closed|broken|damaged|material|made of|shape|"
    r"texture|condition|image|picture|view|what kind|what type)\b"
)


CallOutcome = Literal["ok", "schema_invalid", "timeout", "context_overflow", "http_error"]


class LLMCall(BaseModel):
    """One HTTP request to the model server (an attempt of a routed call) and how it ended."""

    model_config = ConfigDict(frozen=True)

    ms: float = Field(ge=0.0)
    outcome: CallOutcome
    detail: str = ""
    prompt_tokens: int | None = Field(default=None, ge=0, description="the server's usage, when it says")
    completion_tokens: int | None = Field(default=None, ge=0)


def _outcome(exc: LLMError) -> CallOutcome:
    if isinstance(exc, LLMTimeoutError):
        return "timeout"
    if isinstance(exc, LLMContextOverflowError):
        return "context_overflow"
    if isinstance(exc, LLMResponseError):
        return "schema_invalid"
    return "http_error"


def _usage(data: dict[str, Any]) -> dict[str, int]:
    """``usage.prompt_tokens`` / ``completion_tokens`` when the server reports them (non-negative ints)."""
    usage = data.get("usage") if isinstance(data, dict) else None
    if not isinstance(usage, dict):
        return {}
    out = {}
    for k in ("prompt_tokens", "completion_tokens"):
        v = usage.get(k)
        if isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 10_000_000:
            out[k] = v
    return out


class LLMOutput(BaseModel):
    model_config = ConfigDict(frozen=True)

    decision: Decision
    overflow: bool
    context_objects: int
    context_tokens: int
    model_ms: float
    attempts: int
    request_ms: float


@lru_cache(maxsize=8)
def load_prompt(version: str) -> str:
    """``router/prompts/system_<version>.md`` (versioned with the code)."""
    name = f"system_{version}.md"
    try:
        return resources.files("router").joinpath("prompts", name).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise RouterRuntimeError(f"no prompt file router/prompts/{name}", field="prompt_version") from exc


def _arg_summary(schema: dict[str, Any]) -> str:
    props = schema.get("properties", {})
    req = set(schema.get("required", []))
    parts = []
    for k, v in props.items():
        t = v.get("type")
        if "enum" in v:
            t = "|".join(map(str, v["enum"]))
        elif "anyOf" in v:
            ts = [
                a.get("type")
                or ("|".join(map(str, a["enum"])) if "enum" in a else a.get("$ref", "?").split("/")[-1])
                for a in v["anyOf"]
            ]
            t = "|".join(str(x) for x in ts if x != "null")
        elif "$ref" in v:
            t = v["$ref"].split("/")[-1]
        parts.append(f"{k}{'' if k in req else '?'}: {t}")
    return ", ".join(parts)


@lru_cache(maxsize=1)
def tool_catalogue() -> str:
    from tools import tool_schemas

    lines = []
    for name, d in tool_schemas().items():
        desc = d["description"].split(". ")[0].rstrip(".")
        lines.append(f"- {name}({_arg_summary(d['input_schema'])}): {desc}.")
    return "\n".join(lines)


class LLMRouter:
    """Asks an OpenAI-compatible endpoint for a decision."""

    def __init__(self, config: LLMConfig, *, client: httpx.Client | None = None) -> None:
        self.config = config
        headers = {"Authorization": f"Bearer {config.api_key}"} if config.api_key else {}
        self._client = (
            client if client is not None else httpx.Client(timeout=config.timeout_s, headers=headers)
        )
        self.system_prompt = load_prompt(config.prompt_version).replace("{tools}", tool_catalogue())
        # the requests since the last take_calls() (bounded: a server that never reads them keeps the last few)
        self.calls: deque[LLMCall] = deque(maxlen=256)

    def take_calls(self) -> list[LLMCall]:
        """The requests made since the last take_calls() (each attempt of each routed call), forgotten."""
        out = list(self.calls)
        self.calls.clear()
        return out

    def close(self) -> None:
        self._client.close()

    # -- request building ----------------------------------------------------------------------
    def context(
        self,
        inp: RouterInput,
        scene: SceneModel,
        grounded: GroundedReference,
        linker: Linker,
        places: tuple[str, ...] = (),
    ) -> SceneContext:
        return serialize_scene(
            scene,
            text=normalize(inp.utterance),
            grounded=grounded,
            history_ids=linker.history_ids,
            index=linker.index,
            places=places,
            budget_tokens=self.config.context_budget_tokens,
            max_objects=self.config.max_context_objects,
            whole_map=self.config.whole_map,
        )

    def messages(
        self, inp: RouterInput, ctx: SceneContext, grounded: GroundedReference
    ) -> list[dict[str, Any]]:
        g: dict[str, Any] = {"source": grounded.source}
        if grounded.object_ids:
            g["object_ids"] = list(grounded.object_ids)
        if grounded.point is not None:
            g["point"] = [round(c, 3) for c in grounded.point]
        if inp.grounding.ray is not None:
            r = inp.grounding.ray
            g["ray"] = {
                "origin": [round(c, 3) for c in r.origin],
                "direction": [round(c, 3) for c in r.direction],
            }
        hist = []
        for t in inp.history[-self.config.history_turns :] if self.config.history_turns else ():
            hist.append(
                {
                    "said": t.utterance,
                    "decision": t.decision.model_dump(mode="json") if t.decision else None,
                    "objects": list(t.object_ids),
                }
            )
        user_text = (
            f"SCENE\n{ctx.text}\n\nGROUNDING {json.dumps(g)}\nHISTORY {json.dumps(hist)}\n"
            f"ROLE {inp.role}\nREQUEST {inp.utterance}"
        )
        content: str | list[dict[str, Any]] = user_text
        if inp.image is not None and self.config.send_images and _VISUAL_HINT.search(inp.utterance.lower()):
            url = inp.image if inp.image.startswith("data:") else f"data:image/png;base64,{inp.image}"
            content = [{"type": "text", "text": user_text}, {"type": "image_url", "image_url": {"url": url}}]
        return [{"role": "system", "content": self.system_prompt}, {"role": "user", "content": content}]

    def payload(self, messages: list[dict[str, Any]], tool: str | None = None) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": self.config.model,
            "messages": messages,
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
            "stream": False,
        }
        if tool is not None:
            from tools import tool_schemas

            d = tool_schemas()[tool]
            params = {k: v for k, v in d["input_schema"].items() if k != "$schema"}
            body["tools"] = [
                {
                    "type": "function",
                    "function": {"name": tool, "description": d["description"], "parameters": params},
                }
            ]
            body["tool_choice"] = {"type": "function", "function": {"name": tool}}
        elif self.config.response_format == "json_object":  # llama-cpp-python: the schema becomes a grammar
            body["response_format"] = {"type": "json_object", "schema": decision_json_schema()}
        else:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "decision", "schema": decision_json_schema(), "strict": True},
            }
        return body

    # -- the call ------------------------------------------------------------------------------
    def route(
        self,
        inp: RouterInput,
        scene: SceneModel,
        *,
        grounded: GroundedReference,
        linker: Linker,
        places: tuple[str, ...] = (),
        tool: str | None = None,
    ) -> LLMOutput:
        """One decision from the model (``tool``: constrain to that tool's arguments via tool_choice)."""
        t0 = time.perf_counter()
        ctx = self.context(inp, scene, grounded, linker, places)
        messages = self.messages(inp, ctx, grounded)
        model_ms = 0.0
        last: LLMError | None = None
        attempts = 0
        for attempt in range(self.config.max_retries + 1):
            attempts = attempt + 1
            body = self.payload(messages, tool)
            t_req = time.perf_counter()
            try:
                data = self._post(body)
            except LLMError as exc:
                ms = (time.perf_counter() - t_req) * 1000
                model_ms += ms
                self.calls.append(LLMCall(ms=ms, outcome=_outcome(exc), detail=exc.reason[:200]))
                if isinstance(exc, LLMContextOverflowError):
                    raise  # the same prompt cannot fit on a retry: the router falls back to the rules at once
                last = exc
                continue
            ms = (time.perf_counter() - t_req) * 1000
            model_ms += ms
            tokens = _usage(data)
            try:
                self._check_finish(data, tokens)
                decision = self._decision(data, tool)
            except LLMContextOverflowError as exc:
                self.calls.append(
                    LLMCall(ms=ms, outcome="context_overflow", detail=exc.reason[:200], **tokens)
                )
                raise  # a longer prompt (the error fed back) would be cut sooner: fall back at once
            except LLMResponseError as exc:
                self.calls.append(LLMCall(ms=ms, outcome="schema_invalid", detail=exc.reason[:200], **tokens))
                last = exc
                messages = [
                    *messages,
                    {
                        "role": "user",
                        "content": f"Your answer was invalid ({exc.reason}). "
                        "Answer again with one JSON decision that fits the schema.",
                    },
                ]
                continue
            self.calls.append(LLMCall(ms=ms, outcome="ok", **tokens))
            return LLMOutput(
                decision=decision,
                overflow=ctx.overflow,
                context_objects=len(ctx.object_ids),
                context_tokens=ctx.tokens,
                model_ms=model_ms,
                attempts=attempts,
                request_ms=(time.perf_counter() - t0) * 1000,
            )
        assert last is not None
        raise type(last)(f"{last.reason} (after {attempts} attempts)", field=last.field)

    def _post(self, body: dict[str, Any]) -> dict[str, Any]:
        url = self.config.base_url.rstrip("/") + "/chat/completions"
        try:
            r = self._client.post(url, json=body, timeout=self.config.timeout_s)
        except httpx.TimeoutException as exc:
            raise LLMTimeoutError(
                f"no answer from {url} within {self.config.timeout_s} s", field="llm"
            ) from exc
        except httpx.HTTPError as exc:
            raise LLMError(f"{url} unreachable: {type(exc).__name__}", field="llm") from exc
        if r.status_code != 200:
            if r.status_code in (400, 413, 422) and _OVERFLOW.search(r.text[:2000]):
                raise LLMContextOverflowError(
                    f"the prompt does not fit the model's context window ({r.status_code}: {r.text[:200]})",
                    field="context",
                )
            raise LLMError(f"{url} answered HTTP {r.status_code}: {r.text[:200]}", field="llm")
        try:
            data: dict[str, Any] = r.json()
        except ValueError as exc:
            raise LLMResponseError("the completion is not JSON", field="llm") from exc
        return data

    def _check_finish(self, data: dict[str, Any], tokens: dict[str, int]) -> None:
        """An answer the server cut short (``finish_reason: length``): by the context window when it got
        fewer tokens than ``max_tokens`` asked for (llama.cpp shortens the answer to fit the window
        instead of refusing the prompt; a retry's longer prompt cannot help), else by ``max_tokens``."""
        try:
            finish = data["choices"][0].get("finish_reason")
        except (KeyError, IndexError, TypeError, AttributeError):
            return  # _decision names the missing choice
        if finish != "length":
            return
        got = tokens.get("completion_tokens")
        if got is not None and got < self.config.max_tokens:
            raise LLMContextOverflowError(
                f"the context window cut the answer at {got} tokens (prompt {tokens.get('prompt_tokens', '?')} "
                f"tokens, max_tokens {self.config.max_tokens})",
                field="context",
            )
        raise LLMResponseError(
            f"the answer was cut at max_tokens ({self.config.max_tokens})", field="max_tokens"
        )

    @staticmethod
    def _decision(data: dict[str, Any], tool: str | None) -> Decision:
        try:
            msg = data["choices"][0]["message"]
        except (KeyError, IndexError, TypeError) as exc:
            raise LLMResponseError("the completion has no choices[0].message", field="choices") from exc
        if tool is not None:
            calls = msg.get("tool_calls") or []
            if not calls:
                raise LLMResponseError(f"no tool call to {tool}", field="tool_calls")
            fn = calls[0].get("function", {})
            if fn.get("name") != tool:
                raise LLMResponseError(f"called {fn.get('name')!r}, not {tool!r}", field="tool_calls")
            try:
                args = json.loads(fn.get("arguments") or "{}")
            except json.JSONDecodeError as exc:
                raise LLMResponseError("tool arguments are not JSON", field="tool_calls") from exc
            if not isinstance(args, dict):
                raise LLMResponseError("tool arguments are not an object", field="tool_calls")
            return ToolCallDecision(name=tool, arguments=args)
        content = msg.get("content")
        if not isinstance(content, str) or not content.strip():
            raise LLMResponseError("empty content", field="content")
        text = content.strip()
        text = re.sub(r"^```(?:json)?\s*|\s*```$", "", text)
        text = re.sub(r"<think>.*?</think>", "", text, flags=re.S).strip()
        try:
            return parse_decision(text)
        except ValidationError as exc:
            first = exc.errors(include_url=False)[0]
            raise LLMResponseError(
                f"off-schema decision: {'.'.join(map(str, first['loc']))}: {first['msg']}", field="content"
            ) from exc
