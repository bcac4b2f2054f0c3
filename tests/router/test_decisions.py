"""The decision union: discriminated on ``kind``, schema generated and pinned."""

from __future__ import annotations

import json
import os
from pathlib import Path

import jsonschema
import pytest
from pydantic import ValidationError

import router
import tools
from router import (
    ClarifyDecision,
    ConfirmDecision,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
    decision_json_schema,
    is_robot_directed,
    parse_decision,
)
from scene_model import SceneStore

SNAPSHOT = Path(__file__).parent / "snapshots" / "decision_schema.json"


def test_schema_snapshot() -> None:
    schema = decision_json_schema()
    if os.environ.get("UPDATE_SNAPSHOTS") == "1":
        SNAPSHOT.write_text(json.dumps(schema, indent=2, sort_keys=True) + "\n")
    assert schema == json.loads(SNAPSHOT.read_text()), "decision schema changed: UPDATE_SNAPSHOTS=1 to accept"


def test_schema_has_every_kind() -> None:
    schema = decision_json_schema()
    kinds = {
        v["properties"]["kind"]["const"]
        for v in schema["$defs"].values()
        if "kind" in v.get("properties", {})
    }
    assert kinds == set(router.DECISION_KINDS)


@pytest.mark.parametrize(
    ("data", "cls"),
    [
        ({"kind": "tool_call", "name": "describe_object", "arguments": {"object_id": 3}}, ToolCallDecision),
        ({"kind": "mission", "name": "inspect", "arguments": {"target_ids": [3, 4]}}, MissionDecision),
        (
            {
                "kind": "clarify",
                "question": "Which chair?",
                "reason": "ambiguous_target",
                "candidates": [1, 2],
            },
            ClarifyDecision,
        ),
        ({"kind": "refuse", "reason": "no", "policy": "disable_safety"}, RefuseDecision),
        ({"kind": "confirm", "accept": True}, ConfirmDecision),
        ({"kind": "no_call", "reply": "Hello."}, NoCallDecision),
    ],
)
def test_round_trip_and_schema_agree(data: dict[str, object], cls: type) -> None:
    d = parse_decision(data)
    assert isinstance(d, cls)
    jsonschema.validate(json.loads(d.model_dump_json()), decision_json_schema())
    assert parse_decision(d.model_dump_json()) == d


@pytest.mark.parametrize(
    "data",
    [
        {"kind": "teleport", "name": "x"},
        {"kind": "mission", "name": "dance", "arguments": {"target_ids": [1]}},
        {"kind": "clarify", "question": "?", "reason": "because"},
        {"kind": "tool_call", "name": "", "arguments": {}},
        {"kind": "confirm"},
        {"kind": "no_call", "reply": "hi", "extra": 1},
    ],
)
def test_invalid_decisions_are_refused(data: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        parse_decision(data)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(data, decision_json_schema())


def test_robot_directed() -> None:
    assert is_robot_directed(ToolCallDecision(name="navigate_to", arguments={"object_id": 1}))
    assert is_robot_directed(MissionDecision(name="patrol", arguments={"target_ids": [1, 2]}))
    assert not is_robot_directed(ToolCallDecision(name="cancel_mission"))
    assert not is_robot_directed(ToolCallDecision(name="list_objects"))
    assert not is_robot_directed(NoCallDecision(reply="hi"))


def test_tool_call_arguments_validate_into_the_tools_model() -> None:
    ok = ToolCallDecision(name="navigate_to", arguments={"object_id": 3, "standoff_m": 1.5}).typed_arguments()
    assert isinstance(ok, tools.NavigateToArgs) and ok.object_id == 3 and ok.standoff_m == 1.5
    with pytest.raises(tools.ToolArgumentError) as bad:
        ToolCallDecision(
            name="navigate_to", arguments={"object_id": 3, "standoff_m": "far"}
        ).typed_arguments()
    assert bad.value.field == "standoff_m"
    with pytest.raises(tools.ToolArgumentError) as extra:
        ToolCallDecision(name="list_objects", arguments={"colour": "red"}).typed_arguments()
    assert extra.value.field == "colour" and extra.value.issues[0].reason == "unknown argument"
    with pytest.raises(tools.UnknownToolError) as unknown:
        ToolCallDecision(name="fly_to", arguments={}).typed_arguments()
    assert unknown.value.field == "name"
    img = ToolCallDecision(name="answer_visual_question", arguments={"question": "what colour?"})
    assert img.typed_arguments(object_id=2).object_id == 2  # type: ignore[attr-defined]


def test_run_validated_refuses_another_tools_arguments(room_store: SceneStore) -> None:
    ctx = tools.ToolContext(room_store, tools.ToolConfig(search=tools.SearchConfig(embeddings=False)))
    args = ToolCallDecision(name="list_objects", arguments={"label": "sofa"}).typed_arguments()
    assert tools.run_validated(ctx, "list_objects", args).named_ids() != []
    with pytest.raises(tools.ToolArgumentError) as exc:
        tools.run_validated(ctx, "describe_object", args)
    assert exc.value.field == "arguments"
