"""The post-validator: schema checks, deterministic repairs (reported), merge resolution, clarifications."""

from __future__ import annotations

from router_scenes import room, room_objects

from router import (
    ClarifyDecision,
    MissionDecision,
    PostValidator,
    RefuseDecision,
    Router,
    RouterConfig,
    RouterInput,
    ToolCallDecision,
)
from scene_model import MergeEvent, ObjectStatus, SceneModel, SplitEvent

V = PostValidator()


def evolved() -> SceneModel:
    """v3: chair 2 absorbed into chair 3 (v2), the plant removed, table 11 split into 11 and 12 (v3)."""
    objs = []
    for o in room_objects():
        if o.id == 2:
            o = o.model_copy(update={"status": ObjectStatus.ABSORBED})
        if o.id == 70:
            o = o.model_copy(update={"status": ObjectStatus.REMOVED})
        if o.id == 11:
            o = o.model_copy(update={"status": ObjectStatus.REMOVED})
        objs.append(o)
    t11 = next(o for o in room_objects() if o.id == 11)
    objs.append(t11.model_copy(update={"id": 12, "centroid": (7.2, 1.2, 0.375)}))
    objs.append(t11.model_copy(update={"centroid": (6.8, 1.2, 0.375)}))
    objs = [o for o in objs if not (o.id == 11 and o.status is ObjectStatus.REMOVED)]
    return room(3, objs).model_copy(
        update={
            "merges": (MergeEvent(absorbed_id=2, survivor_id=3, version=2, evidence=0.9),),
            "splits": (SplitEvent(source_id=11, result_ids=(11, 12), version=3, evidence=0.8),),
        }
    )


def test_valid_call_passes_unchanged() -> None:
    d = ToolCallDecision(name="describe_object", arguments={"object_id": 20})
    out, rep = V.validate(d, room())
    assert out == d and rep.ok and rep.checked and rep.repairs == () and rep.original is None


def test_repairs_are_reported() -> None:
    out, rep = V.validate(ToolCallDecision(name="describe_object", arguments={"object_id": "20"}), room())
    assert out == ToolCallDecision(name="describe_object", arguments={"object_id": 20})
    assert [r.field for r in rep.repairs] == ["object_id"] and rep.original is not None
    out, rep = V.validate(ToolCallDecision(name="navigate_to", arguments={"point": [5, 2]}), room())
    assert out == ToolCallDecision(name="navigate_to", arguments={"point": [5.0, 2.0, 0.0]})
    out, rep = V.validate(
        ToolCallDecision(name="navigate_to", arguments={"object_id": 20, "standoff_m": 9.0}), room()
    )
    assert (
        out.kind == "tool_call"
        and out.arguments["standoff_m"] == 5.0
        and rep.repairs[0].field == "standoff_m"
    )
    out, rep = V.validate(
        ToolCallDecision(name="highlight_objects", arguments={"object_ids": [1, "3"]}), room()
    )
    assert out == ToolCallDecision(name="highlight_objects", arguments={"object_ids": [1, 3], "mode": "set"})
    out, _ = V.validate(MissionDecision(name="inspect", arguments={"target_ids": [20, 20]}), room())
    assert out == MissionDecision(name="inspect", arguments={"target_ids": [20]})


def test_stale_id_becomes_its_survivor() -> None:
    out, rep = V.validate(
        ToolCallDecision(name="navigate_to", arguments={"object_id": 2}), evolved(), reference_version=1
    )
    assert out == ToolCallDecision(name="navigate_to", arguments={"object_id": 3})
    assert rep.repairs[0].reason == "object 2 was merged into 3"
    out, _ = V.validate(MissionDecision(name="patrol", arguments={"target_ids": [1, 2, 3]}), evolved())
    assert out == MissionDecision(name="patrol", arguments={"target_ids": [1, 3]})


def test_removed_split_unknown_become_clarifications() -> None:
    out, rep = V.validate(MissionDecision(name="reinspect", arguments={"target_ids": [70]}), evolved())
    assert isinstance(out, ClarifyDecision) and out.reason == "stale_target" and not rep.ok
    out, _ = V.validate(ToolCallDecision(name="describe_object", arguments={"object_id": 11}), evolved())
    assert out.kind == "tool_call"  # 11 is one of its own split results and active
    out, _ = V.validate(ToolCallDecision(name="describe_object", arguments={"object_id": 999}), room())
    assert isinstance(out, ClarifyDecision) and out.reason == "unknown_target"


def test_schema_errors_clarify() -> None:
    for d in (
        ToolCallDecision(name="spatial_query", arguments={"relation": "on"}),
        ToolCallDecision(name="navigate_to", arguments={"object_id": 20, "point": [5.0, 2.0, 0.0]}),
        ToolCallDecision(name="list_objects", arguments={"limit": -3}),
        ToolCallDecision(name="teleport", arguments={}),
        ToolCallDecision(name="describe_object", arguments={"object_id": 20, "verbose": True}),
    ):
        out, rep = V.validate(d, room())
        assert isinstance(out, ClarifyDecision), d
        assert not rep.ok and rep.issues


def test_policy_refusal_after_repair() -> None:
    out, _ = V.validate(
        ToolCallDecision(name="navigate_to", arguments={"point": {"x": 1.0, "y": 1.0}}), room()
    )
    assert isinstance(out, RefuseDecision) and out.policy == "inside_obstacle"


def test_validation_can_be_switched_off_but_not_safety() -> None:
    r = Router(RouterConfig(validate_decisions=False))
    res = r.route(RouterInput(utterance="go to 30, 40"), scene=room())
    assert isinstance(res.decision, RefuseDecision) and not res.validation.checked
