"""Session tools (shared state, memory in the store, events) and bad input (typed, nothing executed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from scene_model import open_store
from tools import (
    Event,
    OutOfBoundsError,
    ToolArgumentError,
    ToolContext,
    UnknownMemoryError,
    UnknownObjectIdError,
    UnknownPlaceError,
    UnknownToolError,
    VLMNotConfiguredError,
    execute,
    validate_arguments,
)


def test_highlights_are_shared_per_session_and_published(ctx: ToolContext) -> None:
    events: list[Event] = []
    ctx.events.subscribe(events.append)
    r = execute(ctx, "highlight_objects", {"mode": "set", "object_ids": [9, 4, 3]}, session_id="s1")
    assert r.highlighted == [3, 4]  # type: ignore[attr-defined]  # 9 is absorbed into 3
    execute(ctx, "highlight_objects", {"mode": "add", "object_ids": [1]}, session_id="s1")
    assert ctx.session("s1").highlights == [3, 4, 1]
    assert ctx.session("s2").highlights == []
    assert execute(ctx, "scene_summary", {}, session_id="s1").highlights == [3, 4, 1]  # type: ignore[attr-defined]
    with pytest.raises(UnknownObjectIdError) as e:
        execute(ctx, "highlight_objects", {"mode": "set", "object_ids": [1, 99]}, session_id="s1")
    assert e.value.field == "object_ids.1"
    assert ctx.session("s1").highlights == [3, 4, 1]  # a bad id changes nothing
    execute(ctx, "highlight_objects", {"mode": "clear"}, session_id="s1")
    assert ctx.session("s1").highlights == []
    hl = [e for e in events if e.type == "highlights"]
    assert [e.data["object_ids"] for e in hl] == [[3, 4], [3, 4, 1], []]
    assert all(e.session_id == "s1" for e in hl)


def test_set_viewpoint(ctx: ToolContext) -> None:
    r = execute(ctx, "set_viewpoint", {"object_id": 2})
    assert r.look_at == [4.2, 3.1, 0.8]  # type: ignore[attr-defined]
    with pytest.raises(OutOfBoundsError):
        execute(ctx, "set_viewpoint", {"point": [-3.0, 0.0, 0.0]})
    with pytest.raises(ToolArgumentError):
        execute(ctx, "set_viewpoint", {"object_id": 2, "point": [1.0, 1.0, 0.0]})


def test_memory_persists_in_the_store(ctx: ToolContext, tmp_path: Path) -> None:
    a = execute(ctx, "remember", {"text": "the left drawer sticks", "object_id": 4})
    execute(ctx, "remember", {"text": "charging dock", "point": [7.0, 0.5, 0.0], "place": "Dock"})
    fresh = ToolContext(ctx.store)  # a new process on the same store sees the memory
    got = execute(fresh, "recall", {"object_id": 4})
    assert [m.text for m in got.memories] == ["the left drawer sticks"]  # type: ignore[attr-defined]
    assert execute(fresh, "recall", {"query": "drawer"}).memories[0].id == a.memory.id  # type: ignore[attr-defined]
    assert execute(fresh, "recall", {"place": "dock"}).memories[0].point == [7.0, 0.5, 0.0]  # type: ignore[attr-defined]
    p = execute(fresh, "navigate_to", {"place": "dock"}).proposal  # type: ignore[attr-defined]
    assert (p.waypoints[0].pose.x, p.waypoints[0].pose.y) == (7.0, 0.5)
    with pytest.raises(UnknownPlaceError):
        execute(fresh, "navigate_to", {"place": "kitchen"})
    assert execute(fresh, "forget", {"place": "dock"}).forgotten  # type: ignore[attr-defined]
    with pytest.raises(UnknownMemoryError):
        execute(fresh, "forget", {"place": "dock"})
    with pytest.raises(ToolArgumentError):
        execute(fresh, "remember", {"text": "somewhere", "place": "nowhere"})


@pytest.mark.parametrize(
    ("name", "args", "field"),
    [
        ("describe_object", {}, "object_id"),
        ("describe_object", {"object_id": "3"}, "object_id"),
        ("describe_object", {"object_id": True}, "object_id"),
        ("describe_object", {"object_id": -1}, "object_id"),
        ("describe_object", {"object_id": 1, "extra": 2}, "extra"),
        ("list_objects", {"box": {"min": [0, 0], "max": [1, 1, 1]}}, "box.min"),
        ("list_objects", {"box": {"min": [2, 0, 0], "max": [1, 1, 1]}}, "box"),
        ("list_objects", {"sort_by": "distance"}, "arguments"),
        ("list_objects", {"limit": 0}, "limit"),
        ("navigate_to", {}, "arguments"),
        ("navigate_to", {"object_id": 1, "point": [1, 1, 0]}, "arguments"),
        ("navigate_to", {"point": [1, "x", 0]}, "point.1"),
        ("spatial_query", {"relation": "on"}, "arguments"),
        ("spatial_query", {"relation": "above", "target_id": 1}, "relation"),
        ("start_mission", {"mission": "dance", "target_ids": [1]}, "mission"),
        ("start_mission", {"mission": "inspect", "target_ids": []}, "target_ids"),
        ("highlight_objects", {"mode": "add"}, "arguments"),
    ],
)
def test_bad_arguments_name_the_field_and_execute_nothing(
    ctx: ToolContext, name: str, args: dict[str, object], field: str
) -> None:
    with pytest.raises(ToolArgumentError) as e:
        execute(ctx, name, args)
    assert field in [i.field for i in e.value.issues], e.value.issues
    assert e.value.to_payload()["error"] == "invalid_arguments"
    assert ctx.proposals.list() == [] and ctx.session().highlights == []


def test_unknown_tool(ctx: ToolContext) -> None:
    with pytest.raises(UnknownToolError) as e:
        validate_arguments("fly_to_moon", {})
    assert e.value.http_status == 404 and "navigate_to" in e.value.reason


def test_visual_question_without_endpoint_is_a_clear_error(ctx: ToolContext) -> None:
    with pytest.raises(VLMNotConfiguredError) as e:
        execute(ctx, "answer_visual_question", {"question": "what colour is it?", "object_id": 1})
    assert e.value.field == "vlm.url" and "--vlm-url" in e.value.reason


def test_cancel_is_allowed_on_an_empty_store(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'empty.db'}")
    try:
        r = execute(ToolContext(store), "cancel_mission", {})
        assert r.cancelled == []  # type: ignore[attr-defined]
    finally:
        store.close()
