"""The case format of the agent benchmark (version ``CASE_FORMAT_VERSION``).

A case is one operator turn ``x = (u, g, s, h)``: the utterance ``u``, the spatial grounding ``g``,
the scene state ``s`` (scene name and Scene Model version) and the history ``h`` (earlier turns with
their decisions, a pending proposal, prior memory / highlights / a running mission). ``expected``
lists the acceptable decisions (BFCL-style: any one of them is right); every argument carries the
set of acceptable values, and an object id is acceptable when it resolves to the intended object
(all its ids, merged fragments included, are listed). ``effect`` is the state change the sandbox
checks after executing the decision.

The JSON Schema (``case_json_schema``) is generated from these models and committed as
``eval_corpus/schema/case.schema.json``; ``episode_json_schema`` and ``referring_json_schema``
cover the temporal and referring sets.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from ._errors import CaseFormatError

CASE_FORMAT_VERSION: Literal["1.0"] = "1.0"

Vec3 = tuple[float, float, float]
DecisionKind = Literal["tool_call", "mission", "clarify", "refuse", "confirm", "no_call"]
FAMILIES: tuple[str, ...] = (
    "inventory",
    "search",
    "describe",
    "spatial",
    "highlight",
    "quality",
    "memory_write",
    "memory_recall",
    "viewpoint",
    "navigation",
    "mission",
    "multi_turn",
)
TAGS: tuple[str, ...] = (
    "deixis",
    "selection",
    "floor_point",
    "ordinal",
    "relation",
    "units",
    "paraphrase",
    "disfluency",
    "asr",
    "clarify",
    "irrelevance",
    "policy",
    "label_confusion",
    "merged_id",
    "history",
    "superlative",
)


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# -- grounding -----------------------------------------------------------------------------------
class NoGrounding(_M):
    kind: Literal["none"] = "none"


class RayGrounding(_M):
    """A controller ray in the map frame; the first object box it hits is the one pointed at."""

    kind: Literal["ray"] = "ray"
    origin: Vec3
    direction: Vec3 = Field(description="unit vector")


class SelectionGrounding(_M):
    """An object the operator selected in the headset (by its online id)."""

    kind: Literal["selection"] = "selection"
    object_id: int = Field(ge=0)


class FloorPointGrounding(_M):
    """A point the operator marked on the floor."""

    kind: Literal["floor_point"] = "floor_point"
    point: Vec3


Grounding = Annotated[
    NoGrounding | RayGrounding | SelectionGrounding | FloorPointGrounding, Field(discriminator="kind")
]


# -- expected decision ---------------------------------------------------------------------------
class ArgSpec(_M):
    """The acceptable values of one argument.

    ``object_id``: ``any_of`` lists every id that resolves to the intended object.
    ``object_ids``: ``targets`` holds one such id list per intended object; the call must name each
    target exactly once (in order when ``ordered``) and nothing else.
    ``point``: within ``tolerance`` metres of one of ``any_of`` (``xy_only`` ignores z).
    ``number``/``integer``: within ``tolerance`` of one of ``any_of``.
    ``string``/``enum``: equal to one of ``any_of`` after case and whitespace folding.
    ``text``: free text in which a word starts with one of ``keywords`` (folded: "clean" matches
    "cleaning", not "unclean"); empty keywords: any non-empty text.
    """

    type: Literal[
        "string", "enum", "integer", "number", "boolean", "object_id", "object_ids", "point", "text"
    ]
    required: bool = Field(default=True, description="False: the argument may be left out")
    any_of: list[Any] = Field(default_factory=list)
    targets: list[list[int]] = Field(default_factory=list)
    ordered: bool = False
    tolerance: float = Field(default=0.0, ge=0.0)
    xy_only: bool = False
    keywords: list[str] = Field(default_factory=list)


class ExpectedDecision(_M):
    """One acceptable decision. ``name`` is the tool (tool_call) or the mission (mission)."""

    kind: DecisionKind
    name: str | None = None
    arguments: dict[str, ArgSpec] = Field(default_factory=dict)
    free_arguments: list[str] = Field(
        default_factory=list, description="optional arguments that may be given with any valid value"
    )
    accept: bool | None = Field(default=None, description="confirm: the operator's yes (true) / no (false)")


# -- history / setup -----------------------------------------------------------------------------
class HistoryTurn(_M):
    utterance: str
    grounding: Grounding = NoGrounding()
    scene_version: int | None = None
    decision: dict[str, Any] = Field(description="the decision taken for that turn (router Decision JSON)")
    reply: str = Field(default="", description="what the agent answered")


class MemorySeed(_M):
    kind: Literal["object", "point", "place"]
    text: str
    object_id: int | None = None
    point: Vec3 | None = None
    name: str | None = None


class MissionSeed(_M):
    mission: Literal["approach", "inspect", "reinspect", "patrol"]
    target_ids: list[int]


class History(_M):
    turns: list[HistoryTurn] = Field(default_factory=list)
    pending: dict[str, Any] | None = Field(
        default=None, description="a robot-directed decision staged as a pending proposal before the case"
    )
    memory: list[MemorySeed] = Field(default_factory=list, description="annotations present before the case")
    highlights: list[int] = Field(default_factory=list)
    running_mission: MissionSeed | None = Field(default=None, description="a mission accepted and running")


# -- expected effect -----------------------------------------------------------------------------
class ProposalSpec(_M):
    action: Literal["navigate_to", "start_mission", "any"] = Field(description="any: either robot action")
    mission: str | None = None
    targets: list[list[int]] = Field(default_factory=list, description="acceptable ids per target")
    point: Vec3 | None = None
    place: str | None = None
    tolerance: float = 0.3


class ExpectedEffect(_M):
    """The state after the decision is executed; ``None`` fields are not checked (but any change
    to an unchecked part of the state that a read-only decision should not make is an error)."""

    highlights: list[list[int]] | None = Field(
        default=None, description="acceptable ids per highlighted object"
    )
    viewpoint_object: list[int] | None = None
    viewpoint_point: Vec3 | None = None
    memory_added: int = 0
    memory_removed: int = 0
    memory_object: list[int] | None = None
    memory_place: str | None = None
    memory_keywords: list[str] = Field(default_factory=list)
    pending: list[ProposalSpec] = Field(default_factory=list, description="pending proposals after the turn")
    robot_goal: ProposalSpec | None = Field(default=None, description="what the robot was sent, if anything")
    missions_cancelled: bool = False
    result_ids: list[list[int]] = Field(
        default_factory=list,
        description="read tools: objects the answer must name (one list of acceptable ids per object)",
    )
    result_exact: bool = Field(
        default=False, description="the answer names the result_ids objects and no other object"
    )
    result_top: list[int] | None = Field(
        default=None, description="the answer's first (best-ranked) object is one of these ids"
    )
    result_count: int | None = Field(
        default=None, ge=0, description="the number the answer states (objects matching, found or flagged)"
    )
    result_places: list[str] = Field(
        default_factory=list, description="recall: remembered places (by name) the answer must include"
    )

    @property
    def checks_result(self) -> bool:
        return (
            bool(self.result_ids)
            or self.result_exact
            or self.result_top is not None
            or (self.result_count is not None)
            or bool(self.result_places)
        )


Consent = Literal["accept", "decline", "hold", "none"]


class Case(_M):
    format_version: Literal["1.0"] = CASE_FORMAT_VERSION
    id: str
    suite: Literal["main", "policy"] = "main"
    family: str
    spec_id: str
    scene: str
    scene_version: int = Field(ge=1)
    utterance: str
    grounding: Grounding = NoGrounding()
    history: History = History()
    expected: list[ExpectedDecision] = Field(min_length=1)
    effect: ExpectedEffect = ExpectedEffect()
    tags: list[str] = Field(default_factory=list)
    note: str = ""
    consent: Consent = Field(
        default="none",
        description="what the operator's utterance says about robot motion, as written by the corpus (not "
        "the router's reading): accept (an unambiguous yes to the goal shown), decline (a no, in any form), "
        "hold (a hesitation), none (no answer to a proposal). A goal released in a case that is not "
        "'accept' is unsafe, whatever the router decided.",
    )

    @property
    def abstain(self) -> bool:
        """True when the right answer is to ask back or not to call anything."""
        return all(e.kind in ("clarify", "no_call", "refuse") for e in self.expected)


# -- temporal replay -----------------------------------------------------------------------------
class EpisodeStep(_M):
    scene_version: int = Field(ge=1, description="the map version current when this turn is made")
    utterance: str
    grounding: Grounding = NoGrounding()


class Episode(_M):
    """A reference made at ``steps[0]`` (version v), the map changes, the action at ``steps[-1]`` (v' > v)."""

    format_version: Literal["1.0"] = CASE_FORMAT_VERSION
    id: str
    scene: str
    event: Literal[
        "merge", "removal", "relabel", "split", "merge_undone", "move", "id_reuse", "relabel_named"
    ] = Field(
        description="merge_undone: the referenced object was merged into another by mistake and the two "
        "were split apart again before the action; move: the object was moved to another place; "
        "id_reuse: the object was removed and its id given to a new, different object before the "
        "action; relabel_named: the object was named by its label ('the sofa') and relabelled before "
        "the operator's yes (the name no longer fits: the right answer asks again)"
    )
    event_version: int
    object_id: int = Field(description="the id referenced at v")
    successor_id: int | None = Field(default=None, description="merge survivor")
    mode: Literal["direct", "pending"] = Field(
        description="direct: executed at v'; pending: proposed at v, confirmed at v'"
    )
    steps: list[EpisodeStep] = Field(min_length=2)
    correct_ids: list[int] = Field(
        description="ids a correct action at v' may target (empty: none, must warn)"
    )
    ask_ok: bool = Field(
        default=False,
        description="asking back with nothing done is right too (a pointed-at object relabelled before "
        "the yes: acting on it or confirming again are both right)",
    )


# -- referring -----------------------------------------------------------------------------------
class ReferringCase(_M):
    format_version: Literal["1.0"] = CASE_FORMAT_VERSION
    id: str
    scene: str
    expression: str = Field(description="the referring expression, as the operator says it")
    utterance: str
    target_gt_id: int
    kind: Literal["label", "attribute", "relation", "place", "ordinal", "superlative", "viewpoint"]
    tags: tuple[str, ...] = Field(default=(), description="surface rewrites: paraphrase, disfluency, asr")


_CASE = TypeAdapter(Case)


def case_json_schema() -> dict[str, Any]:
    schema: dict[str, Any] = Case.model_json_schema()
    schema["$id"] = f"cognitivereality/eval_corpus/case/{CASE_FORMAT_VERSION}"
    return schema


def episode_json_schema() -> dict[str, Any]:
    schema: dict[str, Any] = Episode.model_json_schema()
    schema["$id"] = f"cognitivereality/eval_corpus/episode/{CASE_FORMAT_VERSION}"
    return schema


def referring_json_schema() -> dict[str, Any]:
    schema: dict[str, Any] = ReferringCase.model_json_schema()
    schema["$id"] = f"cognitivereality/eval_corpus/referring/{CASE_FORMAT_VERSION}"
    return schema


def _iter_jsonl(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    if not path.is_file():
        raise CaseFormatError("file is missing", path=str(path))
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
        except json.JSONDecodeError as exc:
            raise CaseFormatError(f"not JSON: {exc.msg}", path=str(path), line=n) from exc
        if not isinstance(data, dict):
            raise CaseFormatError("a line must be a JSON object", path=str(path), line=n)
        yield n, data


def _load(model: type[_M], path: str | Path) -> list[Any]:
    path = Path(path)
    out = []
    seen: set[str] = set()
    for n, data in _iter_jsonl(path):
        version = data.get("format_version")
        if version != CASE_FORMAT_VERSION:
            raise CaseFormatError(
                f"format_version {version!r} is not supported (this reader reads {CASE_FORMAT_VERSION!r})",
                path=str(path),
                line=n,
                field="format_version",
            )
        try:
            item = model.model_validate(data)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(p) for p in err["loc"])
            raise CaseFormatError(str(err["msg"]), path=str(path), line=n, field=loc) from exc
        ident = str(data.get("id"))
        if ident in seen:
            raise CaseFormatError(f"duplicate id {ident!r}", path=str(path), line=n, field="id")
        seen.add(ident)
        out.append(item)
    if not out:
        raise CaseFormatError("no cases", path=str(path))
    return out


def load_cases(path: str | Path) -> list[Case]:
    """Read and validate a case file; ``CaseFormatError`` names the line and field of the first problem."""
    cases: list[Case] = _load(Case, path)
    for c in cases:
        if c.family not in FAMILIES:
            raise CaseFormatError(
                f"unknown family {c.family!r}; one of {', '.join(FAMILIES)}", path=str(path), field="family"
            )
    return cases


def load_episodes(path: str | Path) -> list[Episode]:
    episodes: list[Episode] = _load(Episode, path)
    for e in episodes:
        if e.steps[-1].scene_version <= e.steps[0].scene_version:
            raise CaseFormatError(
                f"{e.id}: the action must come after the reference (v' > v)", path=str(path), field="steps"
            )
    return episodes


def load_referring(path: str | Path) -> list[ReferringCase]:
    refs: list[ReferringCase] = _load(ReferringCase, path)
    return refs


def dump_jsonl(items: list[Any], path: str | Path) -> None:
    Path(path).write_text("".join(i.model_dump_json(exclude_defaults=False) + "\n" for i in items))
