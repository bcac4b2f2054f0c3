"""The generated JSON Schemas of every tool are pinned: a change to a model is a visible diff.

Regenerate after an intended change: ``.venv/bin/python tests/tools/test_tool_schemas.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema

import tools

SNAPSHOT = Path(__file__).parent / "snapshots" / "schemas.json"

CONTRACT = {
    "read": [
        "list_objects",
        "find_objects",
        "describe_object",
        "spatial_query",
        "quality_report",
        "scene_summary",
        "recall",
        "mission_status",
        "answer_visual_question",
    ],
    "session": ["highlight_objects", "set_viewpoint", "remember", "forget"],
    "robot": ["navigate_to", "start_mission", "cancel_mission"],
}


def current() -> str:
    return json.dumps(tools.tool_schemas(), indent=1, sort_keys=True) + "\n"


def test_registry_names_and_kinds_follow_the_contract() -> None:
    reg = tools.get_registry()
    assert tools.REGISTRY is reg
    for kind, names in CONTRACT.items():
        for name in names:
            assert reg[name].kind.value == kind, name
    assert sorted(reg) == sorted(n for names in CONTRACT.values() for n in names)
    assert reg["navigate_to"].annotations.needs_confirmation
    assert reg["start_mission"].annotations.needs_confirmation
    assert not reg["cancel_mission"].annotations.needs_confirmation
    assert reg["list_objects"].annotations.read_only and not reg["remember"].annotations.read_only


def test_contract_argument_names() -> None:
    reg = tools.get_registry()

    def props(name: str) -> set[str]:
        return set(reg[name].input_schema()["properties"])

    assert props("list_objects") >= {
        "label", "region", "box", "min_quality_db", "max_quality_db", "min_coverage", "max_coverage",
        "sort_by", "reference", "limit", "offset",
    }  # fmt: skip
    assert props("find_objects") == {"query", "limit"}
    assert props("spatial_query") == {
        "relation",
        "target_id",
        "second_id",
        "label",
        "viewpoint",
        "radius_m",
        "limit",
    }
    assert props("navigate_to") == {"object_id", "point", "place", "standoff_m"}
    assert props("start_mission") == {"mission", "target_ids"}
    assert props("highlight_objects") == {"mode", "object_ids"}
    assert props("remember") == {"text", "object_id", "point", "place"}
    assert props("forget") == {"memory_id", "object_id", "place"}
    assert props("cancel_mission") == {"mission_id"}


def test_schemas_are_valid_draft_2020_12_and_descriptions_are_docstrings() -> None:
    for name, spec in tools.get_registry().items():
        for schema in (spec.input_schema(), spec.output_schema()):
            assert schema["$schema"] == tools.JSON_SCHEMA_DIALECT
            jsonschema.Draft202012Validator.check_schema(schema)
        assert spec.description == " ".join((spec.fn.__doc__ or "").split()), name
        assert spec.input_schema()["additionalProperties"] is False, name


def test_schemas_match_snapshot() -> None:
    assert SNAPSHOT.exists(), "run `python tests/tools/test_tool_schemas.py` to write the snapshot"
    assert current() == SNAPSHOT.read_text(), "tool schemas changed: review and regenerate the snapshot"


if __name__ == "__main__":
    SNAPSHOT.write_text(current())
    print(f"wrote {SNAPSHOT}")
