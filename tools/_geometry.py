"""Safety geometry on a scene snapshot: obstacles, free floor goals, standoff poses (map frame, metres, z up)."""

from __future__ import annotations

import math
from collections.abc import Callable

from scene_model import AABB, SceneObject

from ._boxes import footprint_distance
from ._config import ToolConfig
from ._errors import NoFreeGoalError, NoPathError, OutOfBoundsError
from ._safety import blocking_object, inside_bounds, obstacles
from ._types import Pose2D
from ._view import SceneView


def initial_robot_pose(view: SceneView, config: ToolConfig) -> Pose2D:
    """The scene's published robot pose, else the free floor cell nearest the map centre."""
    if view.scene.robot is not None:
        p = view.scene.robot.position
        return Pose2D(x=p[0], y=p[1], yaw=view.scene.robot.yaw)
    b = view.scene.bounds.aabb
    cx, cy = (b.min[0] + b.max[0]) / 2, (b.min[1] + b.max[1]) / 2
    obs = obstacles(view.scene, config.safety)
    r = config.safety.robot_radius_m
    step = 0.25
    for ring in range(0, 200):
        for k in range(max(1, 8 * ring)):
            a = 2 * math.pi * k / max(1, 8 * ring)
            x, y = cx + ring * step * math.cos(a), cy + ring * step * math.sin(a)
            if inside_bounds(x, y, view.scene, r) and blocking_object(x, y, obs, r) is None:
                return Pose2D(x=x, y=y, yaw=0.0)
    return Pose2D(x=cx, y=cy, yaw=0.0)


FLOOR_Z_TOLERANCE_M = 0.5  # a floor goal's z may differ this much from the map's floor


def check_floor_point(
    point: list[float], view: SceneView, config: ToolConfig, field: str = "point", *, check_z: bool = True
) -> None:
    """A floor goal must be inside the map (with the robot's radius), on the floor (its z within
    ``FLOOR_Z_TOLERANCE_M`` of the floor, when ``check_z``) and not inside an obstacle."""
    x, y = point[0], point[1]
    b = view.scene.bounds.aabb
    floor = view.scene.bounds.floor_z
    if check_z and len(point) > 2 and abs(point[2] - floor) > FLOOR_Z_TOLERANCE_M:
        raise OutOfBoundsError(
            f"({x:.2f}, {y:.2f}, {point[2]:.2f}) is not on the floor: z must be within "
            f"{FLOOR_Z_TOLERANCE_M} m of the floor at z={floor:.2f}",
            field=field,
        )
    if not inside_bounds(x, y, view.scene):
        raise OutOfBoundsError(
            f"({x:.2f}, {y:.2f}) is outside the map: x in [{b.min[0]:.2f}, {b.max[0]:.2f}], "
            f"y in [{b.min[1]:.2f}, {b.max[1]:.2f}]",
            field=field,
        )
    r = config.safety.robot_radius_m
    if not inside_bounds(x, y, view.scene, r):
        raise OutOfBoundsError(
            f"({x:.2f}, {y:.2f}) is closer than the robot radius {r} m to the map edge", field=field
        )
    hit = blocking_object(x, y, obstacles(view.scene, config.safety), r)
    if hit is not None:
        raise OutOfBoundsError(
            f"({x:.2f}, {y:.2f}) is inside (or within {r} m of) object {hit.id} ({hit.label})", field=field
        )


def _exit_distance(b: AABB, cx: float, cy: float, ux: float, uy: float) -> float:
    """Distance from (cx, cy) along unit (ux, uy) to the border of the box footprint."""
    t = math.inf
    for lo, hi, c, u in ((b.min[0], b.max[0], cx, ux), (b.min[1], b.max[1], cy, uy)):
        if abs(u) > 1e-12:
            t = min(t, max((lo - c) / u, (hi - c) / u))
    return max(0.0, t if math.isfinite(t) else 0.0)


def _standoff_distance(b: AABB, cx: float, cy: float, ux: float, uy: float, standoff: float) -> float:
    """t along (ux, uy) from (cx, cy) where the footprint distance equals ``standoff`` (bisection;
    the distance grows monotonically once the ray has left the footprint)."""
    lo = _exit_distance(b, cx, cy, ux, uy)
    hi = lo + standoff
    while footprint_distance(b, cx + hi * ux, cy + hi * uy) < standoff:
        hi += standoff
    for _ in range(60):
        mid = (lo + hi) / 2
        if footprint_distance(b, cx + mid * ux, cy + mid * uy) < standoff:
            lo = mid
        else:
            hi = mid
    return hi


def standoff_goal(
    target: SceneObject,
    standoff_m: float,
    view: SceneView,
    config: ToolConfig,
    start: Pose2D | None,
    *,
    angles: int = 24,
    field: str = "object_id",
    accept: Callable[[Pose2D], bool] | None = None,
) -> Pose2D:
    """A free floor pose ``standoff_m`` from the target's footprint (nearest point), facing its centroid.

    Tries ``angles`` directions, starting with the one towards ``start`` (the shortest approach),
    then alternating either side of it. ``accept`` (the planner's reachability test) can reject a
    free pose; when every free pose is rejected this raises ``NoPathError``.
    """
    cx, cy = target.centroid[0], target.centroid[1]
    base = math.atan2(start.y - cy, start.x - cx) if start is not None else 0.0
    obs = obstacles(view.scene, config.safety)
    r = config.safety.robot_radius_m
    order = [0] + [s * k for k in range(1, angles // 2 + 1) for s in (1, -1)]
    rejected = 0
    for k in order[:angles]:
        a = base + 2 * math.pi * k / angles
        ux, uy = math.cos(a), math.sin(a)
        d = _standoff_distance(target.aabb, cx, cy, ux, uy, standoff_m)
        x, y = cx + d * ux, cy + d * uy
        if not inside_bounds(x, y, view.scene, r):
            continue
        if blocking_object(x, y, obs, r) is not None:
            continue
        pose = Pose2D(x=x, y=y, yaw=math.atan2(cy - y, cx - x))
        if accept is not None and not accept(pose):
            rejected += 1
            continue
        return pose
    if rejected:
        raise NoPathError(
            f"object {target.id} ({target.label}) has {rejected} free floor poses {standoff_m} m from it, "
            "but the robot has no collision-free path to any of them",
            field=field,
        )
    raise NoFreeGoalError(
        f"no free floor pose {standoff_m} m from object {target.id} ({target.label}) in {angles} directions; "
        "try a smaller standoff_m",
        field=field,
    )
