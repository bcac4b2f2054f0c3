"""The decision union: discriminated on ``kind``, schema generated and pinned."""

from __future__ import annotations

import json
import os
from pathlib import Path

import jsonschema
import pytest
from pydantic import ValidationError

import router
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
