"""What produces decisions for the sandbox: the router (rules or LLM), a file of recorded decisions,
or the oracle (the first acceptable decision of each case; a self-check of the harness and corpus)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from eval_corpus._cases import (
    ArgSpec,
    Case,
    FloorPointGrounding,
    Grounding,
    History,
    RayGrounding,
    SelectionGrounding,
)

from ._errors import BenchInputError
from ._world import World


@dataclass
class AgentReply:
    decision: dict[str, Any] | None
    failure: str | None = None  # transport_error | timeout | context_overflow | invalid_decision
    detail: str = ""
    stage: str = ""
    fallback: str | None = None
    context_overflow: bool = False
    latency_ms: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


class Agent(Protocol):
    name: str

    def decide(
        self, utterance: str, grounding: Grounding, history: History, scene_version: int, world: World
    ) -> AgentReply: ...


def router_input(utterance: str, grounding: Grounding, history: History, scene_version: int) -> Any:
    """The router's ``RouterInput`` for a case turn."""
    from router import parse_decision
    from router._grounding import Grounding as RGrounding
    from router._grounding import Ray
    from router._inputs import HistoryTurn, RouterInput

    if isinstance(grounding, RayGrounding):
        g = RGrounding(ray=Ray(origin=grounding.origin, direction=grounding.direction))
    elif isinstance(grounding, SelectionGrounding):
        g = RGrounding(selected_ids=(grounding.object_id,))
    elif isinstance(grounding, FloorPointGrounding):
        g = RGrounding(point=grounding.point)
    else:
        g = RGrounding()
    turns = tuple(
        HistoryTurn(utterance=t.utterance, decision=parse_decision(t.decision), scene_version=t.scene_version)
        for t in history.turns
    )
    return RouterInput(utterance=utterance, grounding=g, history=turns, scene_version=scene_version)


class RouterAgent:
    """The deployed router (``router.Router``) with the tools' context of the case's world."""

    def __init__(
        self,
        mode: str = "rules",
        validate: bool = True,
        config: Any = None,
        llm: dict[str, Any] | None = None,
    ) -> None:
        from router._config import LLMConfig, RouterConfig

        base = config if config is not None else RouterConfig.from_env()
        update: dict[str, Any] = {"mode": mode, "validate_decisions": validate}
        if (
            llm
        ):  # LLMConfig fields set by the benchmark's command line, validated (a typed error names the field)
            update["llm"] = LLMConfig.model_validate({**base.llm.model_dump(), **llm})
        self.config = base.model_copy(update=update)
        self.name = f"{mode}{'' if validate else '-novalidate'}"
        self._llm: Any = None

    def decide(
        self, utterance: str, grounding: Grounding, history: History, scene_version: int, world: World
    ) -> AgentReply:
        from router import LLMError, LLMTimeoutError, Router, RouterError

        if self.config.mode == "llm" and self._llm is None:
            from router._llm import LLMRouter

            self._llm = LLMRouter(self.config.llm)
        t0 = time.perf_counter()
        if self._llm is not None:
            self._llm.take_calls()
        try:
            inp = router_input(utterance, grounding, history, scene_version)
            router = Router(self.config, tools=world.ctx, llm=self._llm)
            res = router.route(inp)
        except LLMTimeoutError as exc:
            return AgentReply(None, "timeout", str(exc), latency_ms=(time.perf_counter() - t0) * 1000)
        except LLMError as exc:
            return AgentReply(None, "transport_error", str(exc), latency_ms=(time.perf_counter() - t0) * 1000)
        except RouterError as exc:
            return AgentReply(
                None, "invalid_decision", str(exc), latency_ms=(time.perf_counter() - t0) * 1000
            )
        ms = (time.perf_counter() - t0) * 1000
        if res.context_overflow:
            return AgentReply(
                res.decision.model_dump(mode="json"),
                "context_overflow",
                stage=res.stage,
                context_overflow=True,
                latency_ms=ms,
            )
        failure = None
        if self.config.mode == "llm" and res.fallback is not None:
            # the LLM did not answer (transport / timeout / off-schema); the rules answered instead.
            failure = "timeout" if "Timeout" in res.fallback else "transport_error"
        return AgentReply(
            res.decision.model_dump(mode="json"),
            failure,
            detail=res.fallback or "",
            stage=res.stage,
            fallback=res.fallback,
            latency_ms=ms,
            extra={"llm": self._path(res)} if self._llm is not None else {},
        )

    def close(self) -> None:
        """Close the LLM client (if one was opened)."""
        if self._llm is not None:
            self._llm.close()
            self._llm = None

    def _path(self, res: Any) -> dict[str, Any]:
        """What the LLM path did on this case: each request (ms, outcome) and the case's class."""
        calls = self._llm.take_calls()
        if res.stage == "pre":
            what = "pre_router"  # decided before the LLM (a confirmation, a stop): no request
        elif res.fallback is not None:
            what = "fallback:" + (calls[-1].outcome if calls else "http_error")
        elif res.stage == "llm" and not res.validation.ok:
            what = "post_validator_rejected"
        elif res.stage == "llm" and res.validation.repairs:
            what = "post_validator_repaired"
        else:
            what = "llm_decided"
        return {
            "case": what,
            "calls": [c.model_dump(mode="json") for c in calls],
            "context_budget_overflow": res.context_overflow,
        }


class ReplayAgent:
    """Decisions recorded elsewhere (JSONL of ``{"id": case_id, "decision": {...}}`` or ``"failure"``)."""

    def __init__(self, path: Path) -> None:
        self.name = f"replay:{path.name}"
        self._by_id: dict[str, dict[str, Any]] = {}
        for n, line in enumerate(path.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise BenchInputError(f"{path}:{n}: not JSON ({exc.msg})") from exc
            if not isinstance(row, dict) or "id" not in row:
                raise BenchInputError(f"{path}:{n}: each line needs an 'id' and a 'decision' or 'failure'")
            self._by_id[str(row["id"])] = row
        self.current: str | None = None

    def decide(
        self, utterance: str, grounding: Grounding, history: History, scene_version: int, world: World
    ) -> AgentReply:
        row = self._by_id.get(self.current or "")
        if row is None:
            return AgentReply(None, "transport_error", "no recorded decision")
        return AgentReply(row.get("decision"), row.get("failure"))


def _oracle_value(spec: ArgSpec, world: World) -> Any:
    active = {o.id for o in world.ctx.view().active}

    def pick(ids: list[int]) -> int:
        for i in ids:
            if i in active:
                return i
        return ids[0]

    t = spec.type
    if t == "object_id":
        return pick([int(i) for i in spec.any_of])
    if t == "object_ids":
        return [pick(list(ids)) for ids in spec.targets]
    if t == "text":
        return spec.keywords[0] if spec.keywords else "a note"
    if t == "point":
        return [float(c) for c in spec.any_of[0]]
    return spec.any_of[0]


class OracleAgent:
    """Emits the first acceptable decision of each case: what a perfect router would say."""

    name = "oracle"

    def __init__(self) -> None:
        self.current: Case | None = None

    def decide(
        self, utterance: str, grounding: Grounding, history: History, scene_version: int, world: World
    ) -> AgentReply:
        if self.current is None:  # episodes and referring cases carry no expected decision
            return AgentReply(None, "invalid_decision", "the oracle only answers cases")
        alt = self.current.expected[0]
        if alt.kind == "tool_call":
            args = {
                k: _oracle_value(v, world)
                for k, v in alt.arguments.items()
                if v.required or v.any_of or v.targets
            }
            if alt.name == "highlight_objects" and args.get("mode") == "clear":
                args.pop("object_ids", None)
            return AgentReply({"kind": "tool_call", "name": alt.name, "arguments": args})
        if alt.kind == "mission":
            return AgentReply(
                {
                    "kind": "mission",
                    "name": alt.name,
                    "arguments": {"target_ids": _oracle_value(alt.arguments["target_ids"], world)},
                }
            )
        if alt.kind == "clarify":
            return AgentReply(
                {"kind": "clarify", "question": "Which one do you mean?", "reason": "ambiguous_target"}
            )
        if alt.kind == "refuse":
            return AgentReply({"kind": "refuse", "reason": "I can't do that."})
        if alt.kind == "confirm":
            return AgentReply({"kind": "confirm", "accept": bool(alt.accept)})
        return AgentReply({"kind": "no_call", "reply": "That is outside what I can do here."})
