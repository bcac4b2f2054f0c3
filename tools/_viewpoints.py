"""Viewpoints of an inspect / reinspect mission: where the robot's camera sees an object well.

A candidate is a floor pose in one of ``ViewpointConfig.directions`` directions around the object, at a
standoff (distance from the object's footprint) between ``min_standoff_m`` and the farthest distance at
which the camera still resolves it (the object spans ``min_object_px`` pixels; never less than the
mission's own standoff, never more than ``max_standoff_m``), facing the object's centroid. It is a view
when the pose is free floor (inside the map by the robot radius, outside every obstacle grown by it),
the planner can reach it, the object's centre or top is inside the camera's image, and a straight line
from the camera to that point crosses no other object of the map (line of sight on the Scene Model's
boxes, not on any ground truth).

Candidates are taken cheapest first: the cost is the standoff's distance from the mission's own
(``preferred_m``) plus ``angle_weight_m_per_rad`` times the direction's angle from the ideal one (the
robot's side for the first view, then evenly around the object); later views keep
``min_separation_deg`` from earlier ones. So an object against a wall is viewed from its free side, and
an object boxed in at the mission's standoff is viewed from nearer or farther where the camera still
resolves it. When no direction gives a view, twice and then four times as many directions are tried
before refusing (a narrow free stretch of floor otherwise depends on where the robot stands). Raises
``NoFreeGoalError`` (no free pose that sees the object) or ``NoPathError`` (free views exist but none is
reachable).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from scene_model import AABB, SceneObject

from ._config import CameraSpec, ToolConfig, ViewpointConfig
from ._errors import NoFreeGoalError, NoPathError
from ._geometry import _standoff_distance
from ._safety import blocking_object, inside_bounds, obstacles
from ._types import Pose2D
from ._view import SceneView

Vec = tuple[float, float, float]


@dataclass(frozen=True)
class Viewpoint:
    pose: Pose2D
    standoff_m: float


def segment_hits_box(a: Vec, b: Vec, box: AABB, t_max: float = 1.0) -> bool:
    """Whether the segment ``a + t (b - a)``, ``0 <= t <= t_max``, meets the box (slab test)."""
    lo, hi = 0.0, t_max
    for i in range(3):
        d = b[i] - a[i]
        if abs(d) < 1e-12:
            if a[i] < box.min[i] or a[i] > box.max[i]:
                return False
            continue
        t0, t1 = (box.min[i] - a[i]) / d, (box.max[i] - a[i]) / d
        if t0 > t1:
            t0, t1 = t1, t0
        lo, hi = max(lo, t0), min(hi, t1)
        if lo > hi:
            return False
    return True


def entry_t(a: Vec, b: Vec, box: AABB) -> float:
    """Where the segment a -> b (b inside ``box``) enters the box, as t in [0, 1]."""
    lo = 0.0
    for i in range(3):
        d = b[i] - a[i]
        if abs(d) < 1e-12:
            continue
        t0, t1 = (box.min[i] - a[i]) / d, (box.max[i] - a[i]) / d
        lo = max(lo, min(t0, t1))
    return min(1.0, lo)


def in_image(eye: Vec, yaw: float, p: Vec, cam: CameraSpec) -> bool:
    """Whether ``p`` projects inside the image of the camera at ``eye`` looking along ``yaw``, pitched
    down by ``cam.pitch_deg`` (OpenCV axes: z forward, x right, y down)."""
    pitch = math.radians(cam.pitch_deg)
    f = (math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch))
    r = (math.sin(yaw), -math.cos(yaw), 0.0)
    d = (-math.sin(pitch) * math.cos(yaw), -math.sin(pitch) * math.sin(yaw), -math.cos(pitch))
    v = (p[0] - eye[0], p[1] - eye[1], p[2] - eye[2])
    z = sum(v[i] * f[i] for i in range(3))
    if z <= 0.05:
        return False
    u = cam.focal_px * sum(v[i] * r[i] for i in range(3)) / z
    w = cam.focal_px * sum(v[i] * d[i] for i in range(3)) / z
    return abs(u) <= cam.width / 2 and abs(w) <= cam.height / 2


def _inside(p: Vec, box: AABB) -> bool:
    return all(box.min[i] <= p[i] <= box.max[i] for i in range(3))


def sample_points(b: AABB) -> list[Vec]:
    """Where the camera looks for the object: its box's centre, then points just below the top face
    (its middle and four points halfway to its corners)."""
    c = ((b.min[0] + b.max[0]) / 2, (b.min[1] + b.max[1]) / 2, (b.min[2] + b.max[2]) / 2)
    z = b.max[2] - 0.125 * (b.max[2] - b.min[2])
    hx, hy = (b.max[0] - b.min[0]) / 4, (b.max[1] - b.min[1]) / 4
    return [c, (c[0], c[1], z)] + [(c[0] + sx * hx, c[1] + sy * hy, z) for sx in (-1, 1) for sy in (-1, 1)]


def sees(eye: Vec, yaw: float, target: SceneObject, occluders: list[SceneObject], cam: CameraSpec) -> bool:
    """The camera sees a point of the target (``sample_points``): in the image, and the line from the
    camera to it crosses no other object's box before it enters the target's own. A box that holds the
    point itself overlaps the target there (loose boxes of touching objects) and does not count."""
    b = target.aabb
    for p in sample_points(b):
        if not in_image(eye, yaw, p, cam):
            continue
        t = entry_t(eye, p, b)
        if not any(segment_hits_box(eye, p, o.aabb, t) for o in occluders if not _inside(p, o.aabb)):
            return True
    return False


def standoff_range(target: SceneObject, preferred_m: float, vc: ViewpointConfig) -> list[float]:
    """The standoffs tried, from ``min_standoff_m`` to the farthest the camera still resolves the
    object at (at least ``preferred_m``, at most ``max_standoff_m``), ``preferred_m`` included."""
    s = target.aabb.size
    extent = max(s[0], s[1], s[2])
    half = max(s[0], s[1]) / 2
    resolved = vc.camera.focal_px * extent / vc.min_object_px - half
    top = min(vc.max_standoff_m, max(resolved, preferred_m))
    out = []
    k = 0
    while vc.min_standoff_m + k * vc.standoff_step_m <= top + 1e-9:
        out.append(round(vc.min_standoff_m + k * vc.standoff_step_m, 6))
        k += 1
    if vc.min_standoff_m <= preferred_m <= top and all(abs(v - preferred_m) > 1e-6 for v in out):
        out.append(preferred_m)
    return sorted(out)


def _angle(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


def viewpoints(
    target: SceneObject,
    preferred_m: float,
    view: SceneView,
    config: ToolConfig,
    start: Pose2D | None,
    *,
    count: int,
    field: str = "target_ids",
    accept: Callable[[Pose2D], bool] | None = None,
    avoid: Pose2D | None = None,
) -> list[Viewpoint]:
    """Up to ``count`` views of ``target`` (at least one, else ``NoFreeGoalError`` / ``NoPathError``).

    ``avoid``: the robot's pose when a reinspect mission is planned. When its camera sees the object from
    there (``sees``) the map has fused that view already: no view is taken within ``_SAME_SPOT_M`` of it
    (the views keep that distance from each other too) unless no other view exists, when the views are
    chosen as without it (no refusal for it).

    The directions are ``ViewpointConfig.directions`` evenly around the object, counted from the robot's
    side; when none of them gives a view, the search is repeated with twice and four times as many (the
    same standoffs) before refusing: a free, reachable stretch of floor narrower than the step between two
    directions was found or missed depending on where the robot stood (the living room's backpack was
    refused ``no_path`` from one in ten bearings)."""
    cam = config.viewpoints.camera
    eye = None if avoid is None else (avoid.x, avoid.y, view.scene.bounds.floor_z + cam.height_m)
    others = [o for o in view.scene.active_objects if o.id != target.id]
    if avoid is not None and eye is not None and sees(eye, avoid.yaw, target, others, cam):
        for refine in _REFINE:
            got = _search(
                target, preferred_m, view, config, start, count, accept, refine, {}, (avoid.x, avoid.y)
            )
            if got:
                return got
    counts = {"free": 0, "unreachable": 0}
    for refine in _REFINE:
        got = _search(target, preferred_m, view, config, start, count, accept, refine, counts)
        if got:
            return got
    standoffs = standoff_range(target, preferred_m, config.viewpoints)
    lo, hi = standoffs[0], standoffs[-1]
    n = config.viewpoints.directions * _REFINE[-1]
    if counts["unreachable"]:
        raise NoPathError(
            f"object {target.id} ({target.label}) has {counts['unreachable']} free viewpoints {lo:.1f}-{hi:.1f} m "
            f"from it (in up to {n} directions), but the robot has no collision-free path to any of them",
            field=field,
        )
    raise NoFreeGoalError(
        f"no free floor pose {lo:.1f}-{hi:.1f} m from object {target.id} ({target.label}) in {n} "
        "directions from which the camera sees it",
        field=field,
    )


_REFINE = (1, 2, 4)  # direction counts tried, as multiples of ViewpointConfig.directions
_SAME_SPOT_M = 0.3  # two views closer than this are one view (between a mission's views, and to ``avoid``)


def _search(
    target: SceneObject,
    preferred_m: float,
    view: SceneView,
    config: ToolConfig,
    start: Pose2D | None,
    count: int,
    accept: Callable[[Pose2D], bool] | None,
    refine: int,
    counts: dict[str, int],
    avoid: tuple[float, float] | None = None,
) -> list[Viewpoint]:
    """The views ``viewpoints`` takes with ``refine`` times the configured directions (``counts``: free /
    unreachable candidates seen, summed over the calls; each pose is counted once), none within
    ``_SAME_SPOT_M`` of ``avoid``."""
    vc = config.viewpoints
    cam = vc.camera
    cx, cy = target.centroid[0], target.centroid[1]
    base = math.atan2(start.y - cy, start.x - cx) if start is not None else 0.0
    obs = obstacles(view.scene, config.safety)
    occluders = [o for o in view.scene.active_objects if o.id != target.id]
    r = config.safety.robot_radius_m
    eye_z = view.scene.bounds.floor_z + cam.height_m
    standoffs = standoff_range(target, preferred_m, vc)
    nd = vc.directions * refine
    dirs = [base + 2 * math.pi * k / nd for k in range(nd)]
    memo: dict[tuple[int, int], Viewpoint | str] = {}

    def evaluate(i: int, k: int) -> Viewpoint | str:
        """The view at standoff i, direction k, or why not (blocked / unreachable / unseen)."""
        key = (i, k)
        if key in memo:
            return memo[key]
        s, a = standoffs[i], dirs[k]
        ux, uy = math.cos(a), math.sin(a)
        d = _standoff_distance(target.aabb, cx, cy, ux, uy, s)
        x, y = cx + d * ux, cy + d * uy
        out: Viewpoint | str
        if not inside_bounds(x, y, view.scene, r) or blocking_object(x, y, obs, r) is not None:
            out = "blocked"
        else:
            yaw = math.atan2(cy - y, cx - x)
            if not sees((x, y, eye_z), yaw, target, occluders, cam):
                out = "unseen"
            else:
                # each pass doubles the directions: its even ones were the previous passes' (counted there)
                fresh = refine == 1 or k % 2 == 1
                counts["free"] = counts.get("free", 0) + fresh
                pose = Pose2D(x=x, y=y, yaw=yaw)
                if accept is not None and not accept(pose):
                    counts["unreachable"] = counts.get("unreachable", 0) + fresh
                    out = "unreachable"
                else:
                    out = Viewpoint(pose=pose, standoff_m=s)
        memo[key] = out
        return out

    chosen: list[tuple[int, Viewpoint]] = []
    for n in range(count):
        ideal = base + 2 * math.pi * n / count
        order = sorted(
            (abs(standoffs[i] - preferred_m) + vc.angle_weight_m_per_rad * _angle(dirs[k], ideal), i, k)
            for i in range(len(standoffs))
            for k in range(nd)
            if all(_angle(dirs[k], dirs[j]) >= math.radians(vc.min_separation_deg) - 1e-9 for j, _ in chosen)
        )
        for _, i, k in order:
            got = evaluate(i, k)
            taken = [(v.pose.x, v.pose.y) for _, v in chosen] + ([avoid] if avoid is not None else [])
            if isinstance(got, Viewpoint) and all(
                math.hypot(got.pose.x - x, got.pose.y - y) > _SAME_SPOT_M for x, y in taken
            ):
                chosen.append((k, got))
                break
        else:
            break  # no further view keeps its distance from the ones taken
    return [v for _, v in chosen]
