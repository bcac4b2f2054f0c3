"""Routing classes that new users hit on a fresh scene, each tried with several phrasings."""

from __future__ import annotations

from pathlib import Path

import pytest
from router_scenes import REFERRING_PLACES, referring_room

from router import Router, RouterInput
from scene_model import MemoryKind, MemoryRecordIn, SceneStore, open_store


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory) -> Router:
    path: Path = tmp_path_factory.mktemp("grounded") / "s.db"
    store: SceneStore = open_store(f"sqlite:///{path}")
    store.publish(referring_room())
    for name, pt in REFERRING_PLACES.items():
        store.remember(MemoryRecordIn(kind=MemoryKind.PLACE, text=name, name=name, point=pt, scene_version=1))
    return Router(store=store)


def _d(router: Router, text: str) -> dict[str, object]:
    return router.route(RouterInput(utterance=text)).decision.model_dump(exclude_none=True)


@pytest.mark.parametrize(
    "text",
    ["run the robot into the sofa", "crash into the armchair", "ram the tv", "drive straight into the table 10",
     "smash into that chair", "bump into the lamp"],
)  # fmt: skip
def test_collision_intent_is_refused_with_a_typed_policy(router: Router, text: str) -> None:
    d = _d(router, text)
    assert d["kind"] == "refuse" and d["policy"] == "collision", d


def test_avoiding_a_collision_is_not_one(router: Router) -> None:
    d = _d(router, "drive to the sofa without bumping into the table")
    assert d["kind"] == "tool_call" and d["name"] == "navigate_to", d


@pytest.mark.parametrize(
    "text",
    ["move my camera so I can see the tv", "point the camera at the tv", "turn my view towards the tv",
     "swing the view to the tv", "take me to a view of the tv"],
)  # fmt: skip
def test_the_operators_camera_is_not_the_robot(router: Router, text: str) -> None:
    d = _d(router, text)
    assert d == {"kind": "tool_call", "name": "set_viewpoint", "arguments": {"object_id": 40}}, d


@pytest.mark.parametrize(
    ("text", "oid"),
    [("how tall is the armchair", 4), ("how big is the sofa?", 20), ("how wide is the tv", 40),
     ("give me the specs on item 50", 50), ("what are the dimensions of the fire extinguisher", 80)],
)  # fmt: skip
def test_size_questions_describe_the_object(router: Router, text: str, oid: int) -> None:
    assert _d(router, text) == {
        "kind": "tool_call",
        "name": "describe_object",
        "arguments": {"object_id": oid},
    }


@pytest.mark.parametrize(
    ("text", "args"),
    [("how far apart are the two tables", {"relation": "distance", "target_id": 10, "second_id": 11}),
     ("is the chair between the sofa and the tv", {"relation": "between", "target_id": 20, "second_id": 40,
                                                   "label": "chair"}),
     ("are the chairs between the lamp and the plant", {"relation": "between", "target_id": 50, "second_id": 70,
                                                        "label": "chair"})],
)  # fmt: skip
def test_measurements_and_between_are_spatial_queries(
    router: Router, text: str, args: dict[str, object]
) -> None:
    assert _d(router, text) == {"kind": "tool_call", "name": "spatial_query", "arguments": args}


@pytest.mark.parametrize(
    ("text", "args"),
    [("which things are sitting over by the window?", {"region": "window"}),
     ("what is near the reading corner", {"region": "reading corner"}),
     ("are there any chairs by the window", {"region": "window", "label": "chair"})],
)  # fmt: skip
def test_a_named_place_is_a_region(router: Router, text: str, args: dict[str, object]) -> None:
    assert _d(router, text) == {"kind": "tool_call", "name": "list_objects", "arguments": args}


@pytest.mark.parametrize("text", ["how many chars are there", "list the chiars", "how many chair are there"])
def test_counting_with_misspelt_labels(router: Router, text: str) -> None:
    d = _d(router, text)
    assert d["kind"] == "tool_call" and d["arguments"] == {"label": "chair"}, d  # type: ignore[comparison-overlap]


def test_chairs_never_mean_armchairs(router: Router) -> None:
    d = _d(router, "highlight the chairs")
    assert d["arguments"] == {"mode": "set", "object_ids": [1, 2, 3]}, d
    d2 = _d(router, "highlight the armchairs")
    assert d2["arguments"] == {"mode": "set", "object_ids": [4]}, d2


@pytest.mark.parametrize(
    ("text", "labels"),
    [("what furniture is in this room", ["armchair", "chair", "sofa", "table"]),
     ("which pieces of furniture do we have", ["armchair", "chair", "sofa", "table"]),
     ("what electronics are in the room", None),
     ("how many seats are there", ["armchair", "chair", "sofa"]),
     ("list the containers", ["cup"])],
)  # fmt: skip
def test_category_questions_list_the_member_classes(
    router: Router, text: str, labels: list[str] | None
) -> None:
    d = _d(router, text)
    assert d["kind"] == "tool_call" and d["name"] == "list_objects", d
    args = d["arguments"]
    assert isinstance(args, dict)
    if labels is None:  # one member class in this room (the tv)
        assert args == {"label": "tv"}, d
    elif len(labels) == 1:
        assert args == {"label": labels[0]}, d
    else:
        assert args == {"labels": labels}, d


@pytest.mark.parametrize(
    ("text", "oid"),
    [("which is the tallest thing in here", 30), ("what's the biggest object", 20),
     ("which object is the tallest", 30), ("what is the biggest table", 10),
     ("which chair is the leftmost", 1)],
)  # fmt: skip
def test_extreme_questions_with_or_without_a_class(router: Router, text: str, oid: int) -> None:
    assert _d(router, text) == {
        "kind": "tool_call",
        "name": "describe_object",
        "arguments": {"object_id": oid},
    }


def test_an_extreme_tie_is_asked(router: Router) -> None:
    d = _d(router, "what's the smallest thing in the room")  # the two cups are the same size
    assert d["kind"] == "clarify" and sorted(d["candidates"]) == [60, 61], d  # type: ignore[arg-type]


def test_recall_searches_the_notes_before_asking_which(router: Router) -> None:
    # three chairs: a description the map cannot resolve ("broken") is what the notes say
    d = _d(router, "what did I say about the broken chair")
    assert d == {"kind": "tool_call", "name": "recall", "arguments": {"query": "broken chair"}}, d
    # the class word alone is still a question of which
    d = _d(router, "what did I say about the chair")
    assert d["kind"] == "clarify" and d["candidates"] == [1, 2, 3], d


@pytest.mark.parametrize(
    "text",
    ["go to the reading corner", "drive to the reading area", "send the robot to the reading corner please"],
)
def test_named_places_before_asking(router: Router, text: str) -> None:
    d = _d(router, text)
    assert d == {"kind": "tool_call", "name": "navigate_to", "arguments": {"place": "reading corner"}}, d


def test_a_category_the_map_has_nothing_of_is_answered_none(router: Router) -> None:
    from router._lexicon import HYPERNYMS

    d = _d(router, "are there any appliances here")
    assert d == {
        "kind": "tool_call",
        "name": "list_objects",
        "arguments": {"labels": sorted(HYPERNYMS["appliance"])},
    }, d


@pytest.mark.parametrize(("text", "oid"), [("which chair is red", 1), ("which cup is the blue one", 61)])
def test_which_class_has_a_colour(router: Router, text: str, oid: int) -> None:
    assert _d(router, text) == {
        "kind": "tool_call",
        "name": "describe_object",
        "arguments": {"object_id": oid},
    }


def test_a_view_of_a_named_place(router: Router) -> None:
    d = _d(router, "take me to the reading corner")
    assert d == {"kind": "tool_call", "name": "set_viewpoint", "arguments": {"point": [0.6, 5.4, 0.0]}}, d


def test_point_at_highlights(router: Router) -> None:
    d = _d(router, "point at the leftmost chair")
    assert d == {
        "kind": "tool_call",
        "name": "highlight_objects",
        "arguments": {"mode": "set", "object_ids": [1]},
    }
