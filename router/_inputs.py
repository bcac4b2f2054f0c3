"""The router's input ``x = (u, g, s, h)`` and its result, as typed models."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ._decisions import Decision
from ._grounding import GroundedReference, Grounding, RayHit

Role = Literal["operator", "agent", "viewer", "observer"]
Stage = Literal["pre", "rules", "llm"]


class HistoryTurn(BaseModel):
    """One earlier turn of the dialogue: what was said and what it was routed to."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    utterance: str = ""
    decision: Decision | None = None
    object_ids: tuple[int, ...] = Field(default=(), description="objects the turn referred to or returned")
    proposal_id: str | None = None
    scene_version: int | None = Field(
        default=None,
        ge=1,
        description="the map version the turn was made on: its ids are checked against it (an id given "
        "to another object since no longer refers to what the turn meant)",
    )

    def referenced_ids(self) -> list[int]:
        """Objects this turn mentioned: its own list, then the ids in its decision's arguments."""
        out = list(self.object_ids)
        d = self.decision
        args: dict[str, Any] = {}
        if d is not None and d.kind in ("tool_call", "mission"):
            args = d.arguments if isinstance(d.arguments, dict) else d.arguments.model_dump()
        for k in ("object_id", "target_id", "second_id"):
            v = args.get(k)
            if isinstance(v, int):
                out.append(v)
        for k in ("object_ids", "target_ids"):
            v = args.get(k)
            if isinstance(v, list):
                out.extend(i for i in v if isinstance(i, int))
        if d is not None and d.kind == "clarify":
            out.extend(d.candidates[:1])
        return out


class RouterInput(BaseModel):
    """One request: the utterance, the grounding, the scene version it was made at, the history."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    utterance: str = Field(max_length=4000)
    grounding: Grounding = Grounding()
    scene_version: int | None = Field(
        default=None, ge=1, description="the version the operator saw; latest if None"
    )
    scene_id: str = "default"
    history: tuple[HistoryTurn, ...] = ()
    session_id: str = "default"
    role: Role = "operator"
    pending_proposal_id: str | None = Field(
        default=None, description="the proposal a yes / no answers (the gate's newest pending one if None)"
    )
    mission_active: bool | None = Field(
        default=None, description="whether a mission runs (asked of the tools if None)"
    )
    image: str | None = Field(
        default=None, description="viewport image, data URL or base64 (visual questions)"
    )


class ValidationIssue(BaseModel):
    model_config = ConfigDict(frozen=True)

    field: str
    reason: str
    repaired: bool = Field(description="true when a deterministic repair fixed it")


class ValidationReport(BaseModel):
    """What the post-validator checked, repaired and refused."""

    model_config = ConfigDict(frozen=True)

    ok: bool = True
    checked: bool = False
    repairs: tuple[ValidationIssue, ...] = ()
    issues: tuple[ValidationIssue, ...] = ()
    original: Decision | None = Field(default=None, description="the decision before repairs / replacement")


class RouteResult(BaseModel):
    """The router's answer for one input."""

    model_config = ConfigDict(frozen=True)

    decision: Decision
    stage: Stage = Field(description="which layer decided: the pre-router, the rules or the LLM")
    validation: ValidationReport = ValidationReport()
    latency_ms: dict[str, float] = Field(default_factory=dict, description="per stage: pre, route, validate")
    fallback: str | None = Field(
        default=None, description="why the LLM path fell back to the rules, if it did"
    )
    ray_hit: RayHit | None = None
    grounded: GroundedReference | None = None
    scene_version: int
    context_overflow: bool = Field(default=False, description="the LLM scene context did not fit its budget")
    context_objects: int = Field(default=0, description="objects serialized into the LLM context")
