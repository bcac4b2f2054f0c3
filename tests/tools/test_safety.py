"""One safety rule for a floor goal: the router's early refusal and the tools' planning agree.

The router used to test ``bottom - floor > obstacle_max_bottom_m`` (not an obstacle) while the tools
tested ``bottom < floor + obstacle_height_m`` (an obstacle): a box starting exactly at 1.2 m was an
obstacle to the router and free floor to the tools. Both now ask ``tools.SafetyConfig``.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import pytest

from router import Router, RouterConfig, RouterRuntimeError, ToolCallDecision, policy_check
from scene_model import AABB, SceneModel, open_store
from tools import (
    OutOfBoundsError,
    ProposalResult,
    SafetyConfig,
    ToolConfig,
    ToolContext,
    execute,
    point_problem,
)

sys.path.insert(0, str(Path(__file__).parent))

from scene_fixture import FAST, _obj, scene

GOAL = [2.3, 0.9, 0.0]  # under the shelf, clear of everything else in the room
_DB = itertools.count()


def _with_shelf(bottom_z: float) -> SceneModel:
    """The fixture room plus object 11, a shelf board over the floor from ``bottom_z`` up."""
    base = scene(1)
    shelf = _obj(11, "shelf", (2.3, 0.9, bottom_z + 0.15), (0.6, 0.6, 0.3), 25.0, 0.8)
    shelf = shelf.model_copy(update={"aabb": AABB(min=(2.0, 0.6, bottom_z), max=(2.6, 1.2, bottom_z + 0.3))})
    return base.model_copy(update={"objects": (*base.objects, shelf)})


def _verdicts(tmp_path: Path, bottom_z: float, cfg: ToolConfig = FAST) -> tuple[str | None, str | None]:
    """(the router's policy, the tools' refused field) for a navigate_to under the shelf."""
    model = _with_shelf(bottom_z)
    decision = ToolCallDecision(name="navigate_to", arguments={"point": GOAL})
    refusal = policy_check(decision, model, cfg.safety)
    store = open_store(f"sqlite:///{tmp_path / f'shelf{next(_DB)}.db'}")
    try:
        store.publish(model)
        try:
            result = execute(ToolContext(store, cfg), "navigate_to", {"point": GOAL})
        except OutOfBoundsError as exc:
            assert "object 11" in exc.reason
            return (None if refusal is None else refusal.policy), exc.field
        assert isinstance(result, ProposalResult)
        return (None if refusal is None else refusal.policy), None
    finally:
        store.close()


def test_a_box_starting_exactly_at_the_limit_blocks_for_router_and_tools(tmp_path: Path) -> None:
    limit = FAST.safety.obstacle_max_bottom_m
    assert _verdicts(tmp_path, limit) == ("inside_obstacle", "point")
    assert point_problem(_with_shelf(limit), GOAL, FAST.safety) == "inside_obstacle:11"


def test_a_box_above_the_limit_blocks_neither(tmp_path: Path) -> None:
    assert _verdicts(tmp_path, FAST.safety.obstacle_max_bottom_m + 0.01) == (None, None)


def test_one_config_moves_both(tmp_path: Path) -> None:
    """Raising the limit in the one SafetyConfig turns the shelf into an obstacle everywhere."""
    high = FAST.model_copy(update={"safety": SafetyConfig(obstacle_max_bottom_m=1.5)})
    assert _verdicts(tmp_path, 1.4, high) == ("inside_obstacle", "point")
    assert _verdicts(tmp_path, 1.4) == (None, None)


def test_router_uses_the_tools_safety_config(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'r.db'}")
    try:
        store.publish(_with_shelf(1.0))
        cfg = FAST.model_copy(update={"safety": SafetyConfig(robot_radius_m=0.4)})
        ctx = ToolContext(store, cfg)
        assert Router(tools=ctx).safety is cfg.safety
        assert Router(RouterConfig(safety=cfg.safety), tools=ctx).validator.safety == cfg.safety
        with pytest.raises(RouterRuntimeError, match="differs"):
            Router(RouterConfig(safety=SafetyConfig()), tools=ctx)
    finally:
        store.close()


def test_safety_config_rejects_bad_values() -> None:
    for bad in ({"robot_radius_m": float("nan")}, {"robot_radius_m": 0.0}, {"obstacle_max_bottom_m": -1.0},
                {"min_standoff_m": 2.0, "max_standoff_m": 1.0}):  # fmt: skip
        with pytest.raises(ValueError):
            SafetyConfig.model_validate(bad)
