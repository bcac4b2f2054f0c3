"""Goal geometry on the Scene Model: map bounds, obstacles, and approach goals at a standoff.

Frames: every point is in the ``map`` frame, metres, z up; the floor is ``z = bounds.floor_z``.
A goal is a floor point the robot base should reach. An *obstacle* is an active object whose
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
    bounds_margin_m: float = Field(default=0.1, ge=0.0, description="goals this close to a wall are out")
    obstacle_max_bottom_m: float = Field(
        default=1.2, ge=0.0, description="objects whose bottom is higher above the floor do not block"
    )
    approach_directions: int = Field(default=16, ge=4, le=360, description="candidate headings tried")
    default_standoff_m: float = Field(default=1.2, ge=0.0, le=10.0)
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


def footprint_radius(obj: SceneObject) -> float:
    """Half the diagonal of the object's x-y footprint: the distance from its centre to a corner."""
    sx, sy, _ = obj.aabb.size
    return 0.5 * math.hypot(sx, sy)


def approach_goal(
    scene: SceneModel,
    target: SceneObject,
    standoff_m: float,
    cfg: GeometryConfig,
    *,
    toward: Vec3 | None = None,
) -> tuple[Vec3, float] | None:
    """A free floor point ``standoff_m`` from the target's footprint, and the yaw that faces it.

    Headings are tried in order of their angle from ``toward`` (the robot, else the map centre), so the
    result is deterministic; None when every heading is blocked or outside the map.
    """
    cx, cy, _ = target.centroid
    ref = toward if toward is not None else scene.bounds.aabb.center
    base = math.atan2(ref[1] - cy, ref[0] - cx) if (ref[0], ref[1]) != (cx, cy) else 0.0
    step = 2 * math.pi / cfg.approach_directions
    offsets = [0.0]
    for k in range(1, cfg.approach_directions // 2 + 1):
        offsets += [k * step, -k * step]
    radius = footprint_radius(target) + standoff_m
    floor_z = scene.bounds.floor_z
    for off in offsets[: cfg.approach_directions]:
        a = base + off
        p: Vec3 = (cx + radius * math.cos(a), cy + radius * math.sin(a), floor_z)
        if in_map(scene, p, cfg) and not blocking_objects(scene, p, cfg, ignore=frozenset({target.id})):
            yaw = math.atan2(cy - p[1], cx - p[0])
            return p, yaw
    return None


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
