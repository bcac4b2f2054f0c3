"""Policy geometry on the Scene Model: is a floor goal inside the map and clear of obstacles?

Frames: every point is in the ``map`` frame, metres, z up; the floor is ``z = bounds.floor_z``.
The pre-router and the validator refuse a goal early with this; the tools re-check when they plan. An *obstacle* is an active object whose
footprint (AABB in x-y, inflated by the robot radius) contains the point and whose bottom is below
``obstacle_max_bottom_m`` above the floor (a lamp hanging from the ceiling does not block the base).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from scene_model import SceneModel, SceneObject, Vec3


class GeometryConfig(BaseModel):
    """Safety margins; injected by the gate and the validator, never chosen by a model."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot_radius_m: float = Field(default=0.3, ge=0.0, description="footprint inflation for obstacles")
    bounds_margin_m: float = Field(default=0.3, ge=0.0, description="goals this close to a wall are out")
    obstacle_max_bottom_m: float = Field(
        default=1.2, ge=0.0, description="objects whose bottom is higher above the floor do not block"
    )
    min_standoff_m: float = Field(default=0.3, ge=0.0)
    max_standoff_m: float = Field(default=5.0, ge=0.0)


def in_map(scene: SceneModel, point: Vec3, cfg: GeometryConfig) -> bool:
    """True when the point's x-y lies inside the map bounds, at least ``bounds_margin_m`` from the edge."""
    lo, hi = scene.bounds.aabb.min, scene.bounds.aabb.max
    m = cfg.bounds_margin_m
    return lo[0] + m <= point[0] <= hi[0] - m and lo[1] + m <= point[1] <= hi[1] - m


def blocking_objects(
    scene: SceneModel, point: Vec3, cfg: GeometryConfig, *, ignore: frozenset[int] = frozenset()
) -> list[SceneObject]:
    """Active objects whose inflated footprint contains the floor point ``point``."""
    r = cfg.robot_radius_m
    floor_z = scene.bounds.floor_z
    out = []
    for obj in scene.active_objects:
        if obj.id in ignore:
            continue
        if obj.aabb.min[2] - floor_z > cfg.obstacle_max_bottom_m:
            continue
        if (
            obj.aabb.min[0] - r <= point[0] <= obj.aabb.max[0] + r
            and obj.aabb.min[1] - r <= point[1] <= obj.aabb.max[1] + r
        ):
            out.append(obj)
    return out


def point_problem(scene: SceneModel, point: Vec3, cfg: GeometryConfig) -> str | None:
    """Why a floor goal is not allowed (``outside_map`` / ``inside_obstacle:<id>``), or None if it is fine."""
    if not all(math.isfinite(c) for c in point):
        return "outside_map"
    if not in_map(scene, point, cfg):
        return "outside_map"
    blockers = blocking_objects(scene, point, cfg)
    if blockers:
        return f"inside_obstacle:{blockers[0].id}"
    return None
