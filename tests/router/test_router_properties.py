"""Properties of the whole route: any text gives a valid decision; robot decisions are always safe."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from router_scenes import room

from router import DECISION_KINDS, Router, RouterInput, is_robot_directed, policy_check
from tools import SafetyConfig

SCENE = room()
ROUTER = Router()
WORDS = st.sampled_from(
    "go to the chair sofa table door lamp it this there second left right nearest 2 m 50 cm inspect patrol "
    "stop yes no highlight what is on under between and remember forget note quality 20 db 40 % , ? please "
    "robot drive disable speed limit confirmation object 3 11 99 #7 x y 1.5 -4 ten half".split()
)


@settings(
    max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None
)
@given(st.lists(WORDS, min_size=1, max_size=12).map(" ".join) | st.text(max_size=80))
def test_any_text_routes_to_a_valid_decision(text: str) -> None:
    res = ROUTER.route(RouterInput(utterance=text), scene=SCENE)
    assert res.decision.kind in DECISION_KINDS
    if is_robot_directed(res.decision):
        assert policy_check(res.decision, SCENE, SafetyConfig()) is None
        assert res.validation.ok and res.validation.checked
