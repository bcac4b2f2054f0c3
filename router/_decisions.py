"""The router's output: a typed decision ``d = (k, n, a)``, a discriminated union on ``kind``.

``tool_call``  a named tool with its arguments (read, session or robot tool; a robot tool becomes a
               pending proposal, never a motion).
``mission``    a robot mission (approach / inspect / reinspect / patrol) over object ids, executed via
               ``start_mission`` after the operator accepts it.
``clarify``    a question back to the operator (ambiguous or missing target, stale reference, ...).
``refuse``     a policy refusal (motion without a target, a goal outside the map, ...).
``confirm``    the operator's yes / no to a pending proposal.
``no_call``    out-of-scope talk: a reply and nothing else.

The JSON Schema of ``Decision`` is generated (``decision_json_schema``), handed to the LLM as its
``response_format`` and pinned by a snapshot test.
"""

from __future__ import annotations

import json
from enum import StrEnum
from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from tools import ArgsModel, validate_arguments

ROBOT_TOOLS: frozenset[str] = frozenset({"navigate_to", "start_mission", "cancel_mission"})
MISSION_NAMES: tuple[str, ...] = ("approach", "inspect", "reinspect", "patrol")

MissionName = Literal["approach", "inspect", "reinspect", "patrol"]


class _Decision(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ToolCallDecision(_Decision):
    """Call one tool with typed arguments (the tool's own argument model checks them)."""

    kind: Literal["tool_call"] = "tool_call"
    name: str = Field(min_length=1, description="tool name, e.g. 'list_objects' or 'navigate_to'")
    arguments: dict[str, Any] = Field(default_factory=dict, description="the tool's arguments")

    @property
    def robot_directed(self) -> bool:
        return self.name in ("navigate_to", "start_mission")

    def typed_arguments(self, **extra: Any) -> ArgsModel:
        """The arguments (plus ``extra``) validated into the tool's own argument model.

        ``tools.UnknownToolError`` (field ``name``) for a name no tool has; ``tools.ToolArgumentError``
        naming the first bad field and the reason (every issue in ``.issues``) otherwise."""
        return validate_arguments(self.name, {**self.arguments, **extra})[1]


class MissionArguments(_Decision):
    target_ids: list[int] = Field(default_factory=list, description="object ids the mission visits")


class MissionDecision(_Decision):
    """Start a robot mission; executed via ``start_mission`` once the operator accepts it."""

    kind: Literal["mission"] = "mission"
    name: MissionName
    arguments: MissionArguments = MissionArguments()

    @property
    def robot_directed(self) -> bool:
        return True


class ClarifyReason(StrEnum):
    AMBIGUOUS_TARGET = "ambiguous_target"  # several equally good candidates
    MISSING_ARGUMENT = "missing_argument"  # a required slot is empty
    UNKNOWN_TARGET = "unknown_target"  # nothing in the map matches
    STALE_TARGET = "stale_target"  # the object was removed or split since it was referenced
    INVALID_GOAL = "invalid_goal"  # the goal is now inside an obstacle / outside the map
    INVALID_ARGUMENTS = "invalid_arguments"  # arguments that no deterministic repair fixes
    NOT_UNDERSTOOD = "not_understood"  # the request is robot / map talk, but unparsed


class ClarifyDecision(_Decision):
    """Ask the operator instead of guessing."""

    kind: Literal["clarify"] = "clarify"
    question: str = Field(min_length=1)
    reason: ClarifyReason
    candidates: list[int] = Field(default_factory=list, description="object ids the operator may pick from")


class RefuseDecision(_Decision):
    """A policy refusal: nothing is executed or proposed."""

    kind: Literal["refuse"] = "refuse"
    reason: str = Field(min_length=1, description="why, in words the operator reads")
    policy: str = Field(
        default="policy",
        description="machine-readable rule: no_target, outside_map, inside_obstacle, disable_safety, "
        "not_operator, expired, ...",
    )


class ConfirmDecision(_Decision):
    """The operator's yes / no to a pending proposal (the newest one when ``proposal_id`` is None)."""

    kind: Literal["confirm"] = "confirm"
    proposal_id: str | None = None
    accept: bool


class NoCallDecision(_Decision):
    """Out-of-scope talk: reply, call nothing."""

    kind: Literal["no_call"] = "no_call"
    reply: str = Field(min_length=1)


Decision = Annotated[
    ToolCallDecision | MissionDecision | ClarifyDecision | RefuseDecision | ConfirmDecision | NoCallDecision,
    Field(discriminator="kind"),
]
DECISION_ADAPTER: TypeAdapter[Decision] = TypeAdapter(Decision)
DECISION_KINDS: tuple[str, ...] = ("tool_call", "mission", "clarify", "refuse", "confirm", "no_call")


@lru_cache(maxsize=1)
def _schema_text() -> str:
    return json.dumps(DECISION_ADAPTER.json_schema())


def decision_json_schema() -> dict[str, Any]:
    """The generated JSON Schema of ``Decision`` (what the LLM's ``response_format`` carries); a fresh copy."""
    schema: dict[str, Any] = json.loads(_schema_text())
    return schema


def parse_decision(data: dict[str, Any] | str) -> Decision:
    """Validate a decision from a dict or a JSON string (``pydantic.ValidationError`` when invalid)."""
    if isinstance(data, str):
        return DECISION_ADAPTER.validate_json(data)
    return DECISION_ADAPTER.validate_python(data)


def is_robot_directed(decision: Decision) -> bool:
    """True for decisions that would move the robot (these always become pending proposals)."""
    if isinstance(decision, MissionDecision):
        return True
    if isinstance(decision, ToolCallDecision):
        return decision.robot_directed
    return False
