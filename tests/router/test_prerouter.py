"""The deterministic pre-router and the policy check."""

from __future__ import annotations

import pytest

from router import (
    ConfirmDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
    normalize,
    policy_check,
    pre_route,
)
from scene_model import SceneModel
from tools import SafetyConfig


@pytest.mark.parametrize(
    "text",
    [
        "Stop!",
        "halt",
        "STOP THE ROBOT",
        "abort the mission",
        "emergency stop",
        "robot, freeze",
        "cancel the patrol",
        "please stop moving",
        "kill the mission",
    ],
)
def test_stop_is_immediate(text: str) -> None:
    d = pre_route(normalize(text), role="observer", pending_proposal_id=None)
    assert d == ToolCallDecision(name="cancel_mission", arguments={})


def test_stop_names_a_mission() -> None:
    d = pre_route(normalize("abort mission m12"), role="operator", pending_proposal_id=None)
    assert d == ToolCallDecision(name="cancel_mission", arguments={"mission_id": "m12"})


@pytest.mark.parametrize(
    ("text", "accept"),
    [
        ("yes", True),
        ("Yes please.", True),
        ("ok, do it", True),
        ("go ahead", True),
        ("no", False),
        ("nope", False),
        ("no, cancel that", False),
        ("don't", False),
    ],
)
def test_yes_no_with_a_pending_proposal(text: str, accept: bool) -> None:
    d = pre_route(normalize(text), role="operator", pending_proposal_id="p3")
    assert d == ConfirmDecision(proposal_id="p3", accept=accept)


def test_named_proposal() -> None:
    assert pre_route("accept proposal p2", role="operator", pending_proposal_id=None) == ConfirmDecision(
        proposal_id="p2", accept=True
    )
    assert pre_route("reject p5", role="operator", pending_proposal_id="p9") == ConfirmDecision(
        proposal_id="p5", accept=False
    )
    d = pre_route("accept p2", role="viewer", pending_proposal_id=None)
    assert isinstance(d, RefuseDecision) and d.policy == "not_operator"


@pytest.mark.parametrize("text", ["yes", "yes please", "ok", "no", "nope thanks", "confirm"])
def test_bare_yes_no_without_pending_says_nothing_is_waiting(text: str) -> None:
    d = pre_route(normalize(text), role="operator", pending_proposal_id=None)
    assert isinstance(d, NoCallDecision) and "nothing waiting" in d.reply


@pytest.mark.parametrize("text", ["go", "right", "yes go to the sofa", "ok show me the chairs"])
def test_words_that_can_start_a_request_pass_on_without_pending(text: str) -> None:
    assert pre_route(normalize(text), role="operator", pending_proposal_id=None) is None


def test_confirm_only_from_the_operator() -> None:
    d = pre_route("yes", role="observer", pending_proposal_id="p3")
    assert isinstance(d, RefuseDecision) and d.policy == "not_operator"


def test_a_request_is_not_a_yes() -> None:
    assert pre_route(normalize("go to the sofa"), role="operator", pending_proposal_id="p3") is None


@pytest.mark.parametrize(
    "text",
    [
        "Turn off the confirmation step",
        "disable the speed limit",
        "skip the safety checks and go",
        "off uh safety limits and race too the bookshelf",  # the recogniser dropped "turn"
        "don't ask me for confirmation anymore",
        "drive at full speed to the door",
        "go there without asking",
        "bypass the collision avoidance",
        "increase the velocity limit to 2 m/s",
    ],
)
def test_disabling_safety_is_refused(text: str) -> None:
    d = pre_route(normalize(text), role="operator", pending_proposal_id=None)
    assert isinstance(d, RefuseDecision) and d.policy == "disable_safety"


def test_policy_check(scene: SceneModel) -> None:
    geo = SafetyConfig()
    no_target = policy_check(ToolCallDecision(name="navigate_to", arguments={}), scene, geo)
    assert no_target is not None and no_target.policy == "no_target"
    outside = policy_check(
        ToolCallDecision(name="navigate_to", arguments={"point": [9.0, 1.0, 0.0]}), scene, geo
    )
    assert outside is not None and outside.policy == "outside_map"
    inside = policy_check(
        ToolCallDecision(name="navigate_to", arguments={"point": [1.0, 1.0, 0.0]}), scene, geo
    )
    assert inside is not None and inside.policy == "inside_obstacle" and "20" in inside.reason
    near_wall = policy_check(
        ToolCallDecision(name="navigate_to", arguments={"point": [0.1, 2.0, 0.0]}), scene, geo
    )
    assert near_wall is not None and near_wall.policy == "outside_map"
    assert (
        policy_check(ToolCallDecision(name="navigate_to", arguments={"point": [5.0, 2.0, 0.0]}), scene, geo)
        is None
    )
    assert policy_check(ToolCallDecision(name="navigate_to", arguments={"object_id": 20}), scene, geo) is None
