"""The safety rules every layer applies to a floor goal: one config, one set of predicates.

The router's pre-router and post-validator refuse a goal early with ``point_problem``; the tools
re-check with the same predicates when they plan (``tools._geometry``, ``tools._planning``); the
confirmation gate re-plans through the tools. Frames: every point is in the ``map`` frame, metres,
z up; the floor is ``z = bounds.floor_z``.

An *obstacle* is an active object whose bottom is at most ``obstacle_max_bottom_m`` above the floor
(a lamp hanging from the ceiling does not block the base; a shelf board at exactly that height
does). A floor goal is allowed when its x-y is inside the map at least ``robot_radius_m`` from the
edge and outside every obstacle footprint grown by ``robot_radius_m``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from pydantic import BaseModel, ConfigDict, Field, model_validator

from scene_model import SceneModel, SceneObject


class SafetyConfig(BaseModel):
    """Safety margins; injected by the tools, the validator and the gate, never chosen by a model."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot_radius_m: float = Field(
        default=0.30,
        gt=0.0,
        le=5.0,
        allow_inf_nan=False,
        description="the robot's footprint radius: obstacle footprints and the map edge are kept this far",
    )
    obstacle_max_bottom_m: float = Field(
        default=1.2,
        ge=0.0,
        le=10.0,
        allow_inf_nan=False,
        description="an object whose bottom is at most this high above the floor blocks the robot",
    )
    min_standoff_m: float = Field(default=0.3, ge=0.0, le=50.0, allow_inf_nan=False)
    max_standoff_m: float = Field(default=5.0, ge=0.0, le=50.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _standoff_range(self) -> SafetyConfig:
        if self.min_standoff_m > self.max_standoff_m:
            raise ValueError("min_standoff_m must not exceed max_standoff_m")
        return self


def is_obstacle(obj: SceneObject, floor_z: float, cfg: SafetyConfig) -> bool:
    """True when ``obj`` blocks the robot's base (its bottom is low enough)."""
    return obj.aabb.min[2] - floor_z <= cfg.obstacle_max_bottom_m


def obstacles(scene: SceneModel, cfg: SafetyConfig) -> list[SceneObject]:
    """The active objects that block the robot's base."""
    floor_z = scene.bounds.floor_z
    return [o for o in scene.active_objects if is_obstacle(o, floor_z, cfg)]


def blocking_object(x: float, y: float, obs: Iterable[SceneObject], clearance: float) -> SceneObject | None:
    """The first obstacle whose footprint, grown by ``clearance``, contains (x, y)."""
    for o in obs:
        b = o.aabb
        if (
            b.min[0] - clearance <= x <= b.max[0] + clearance
            and b.min[1] - clearance <= y <= b.max[1] + clearance
        ):
            return o
    return None


def inside_bounds(x: float, y: float, scene: SceneModel, margin: float = 0.0) -> bool:
    """True when (x, y) lies inside the map's footprint, at least ``margin`` from its edge."""
    b = scene.bounds.aabb
    return b.min[0] + margin <= x <= b.max[0] - margin and b.min[1] + margin <= y <= b.max[1] - margin


def point_problem(scene: SceneModel, point: tuple[float, ...] | list[float], cfg: SafetyConfig) -> str | None:
    """Why a floor goal is not allowed (``outside_map`` / ``inside_obstacle:<id>``), or None if it is fine.

    ``outside_map`` covers both a point off the map and one closer than the robot radius to its edge.
    """
    x, y = point[0], point[1]
    if not (math.isfinite(x) and math.isfinite(y)):
        return "outside_map"
    if not inside_bounds(x, y, scene, cfg.robot_radius_m):
        return "outside_map"
    hit = blocking_object(x, y, obstacles(scene, cfg), cfg.robot_radius_m)
    return None if hit is None else f"inside_obstacle:{hit.id}"
