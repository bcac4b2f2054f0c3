"""``spatial_query``: relations from the objects' 3D boxes (map frame, metres, z up).

Left/right are taken in the viewer's frame: standing at the viewpoint (robot or operator) looking
at the target's centroid, +left is the line of sight rotated +90 degrees about +z.
"""

from __future__ import annotations

import math

from scene_model import SceneObject

from ._args import SpatialQueryArgs
from ._boxes import box_gap, footprint_overlap
from ._convert import brief
from ._results import SpatialHit, SpatialQueryResult
from ._scope import CallScope
from ._types import Pose2D, ResolvedRef

_ON_TOL_M = 0.10  # an object "on" a surface starts within this of the surface's top
_SIDE_MIN_M = 0.10  # lateral offset needed to call something left / right


def _candidates(objs: tuple[SceneObject, ...], label: str | None, exclude: set[int]) -> list[SceneObject]:
    want = label.strip().lower() if label else None
    return [o for o in objs if o.id not in exclude and (want is None or o.label.lower() == want)]


def spatial_query_impl(scope: CallScope, a: SpatialQueryArgs) -> SpatialQueryResult:
    view = scope.view
    ctx = scope.ctx
    target: SceneObject | None = None
    second: SceneObject | None = None
    tref: ResolvedRef | None = None
    sref: ResolvedRef | None = None
    if a.target_id is not None:
        target, tref = ctx.resolve(view, a.target_id, field="target_id")
    if a.second_id is not None:
        second, sref = ctx.resolve(view, a.second_id, field="second_id")
    exclude = {o.id for o in (target, second) if o is not None}
    cands = _candidates(view.active, a.label, exclude)
    frame = "map"
    vp: Pose2D | None = None
    hits: list[tuple[float, SceneObject, float | None, str]] = []  # (sort key, obj, value, why)
    distance_m = centroid_m = None

    if a.relation == "near":
        assert target is not None
        r = a.radius_m if a.radius_m is not None else ctx.config.near_radius_m
        for o in cands:
            g = box_gap(target.aabb, o.aabb)
            if g <= r:
                hits.append((g, o, g, f"box gap {g:.2f} m <= {r:.2f} m"))
    elif a.relation in ("on", "under"):
        assert target is not None
        top, bottom = target.aabb.max[2], target.aabb.min[2]
        for o in cands:
            ov = footprint_overlap(target.aabb, o.aabb)
            if ov <= 0.2:
                continue
            if a.relation == "on" and abs(o.aabb.min[2] - top) <= _ON_TOL_M:
                hits.append((-ov, o, o.aabb.min[2] - top, f"rests on its top (footprint overlap {ov:.0%})"))
            elif (
                a.relation == "under"
                and o.aabb.max[2] <= top - _ON_TOL_M / 2
                and o.aabb.min[2] >= bottom - 0.05
            ):
                if o.aabb.max[2] <= top:
                    hits.append((-ov, o, top - o.aabb.max[2], f"below its top (footprint overlap {ov:.0%})"))
    elif a.relation in ("left_of", "right_of"):
        assert target is not None
        vp = ctx.viewpoint_pose(a.viewpoint, scope.session_id)
        fx, fy = target.centroid[0] - vp.x, target.centroid[1] - vp.y
        n = math.hypot(fx, fy)
        if n < 1e-6:  # standing on the target: use the viewer's heading
            fx, fy, n = math.cos(vp.yaw), math.sin(vp.yaw), 1.0
        fx, fy = fx / n, fy / n
        lx, ly = -fy, fx
        frame = f"{a.viewpoint} view: at ({vp.x:.2f}, {vp.y:.2f}) looking at object {target.id}"
        sign = 1.0 if a.relation == "left_of" else -1.0
        for o in cands:
            dx, dy = o.centroid[0] - target.centroid[0], o.centroid[1] - target.centroid[1]
            lateral = sign * (dx * lx + dy * ly)
            depth = dx * fx + dy * fy
            if lateral > _SIDE_MIN_M and lateral >= 0.5 * abs(depth):
                d = math.hypot(dx, dy)
                side = "left" if sign > 0 else "right"
                hits.append(
                    (d, o, round(lateral, 4), f"{lateral:.2f} m to the {side} as seen from the {a.viewpoint}")
                )
    elif a.relation == "between":
        assert target is not None and second is not None
        ax, ay = target.centroid[0], target.centroid[1]
        bx, by = second.centroid[0], second.centroid[1]
        L = math.hypot(bx - ax, by - ay)
        if L > 1e-6:
            ux, uy = (bx - ax) / L, (by - ay) / L
            width = max(0.5, 0.25 * L)
            for o in cands:
                px, py = o.centroid[0] - ax, o.centroid[1] - ay
                t = px * ux + py * uy
                off = abs(-px * uy + py * ux)
                if 0.0 < t < L and off <= width:
                    hits.append((off, o, round(off, 4), f"{off:.2f} m off the line, {t / L:.0%} of the way"))
    elif a.relation in ("nearest", "farthest"):
        sign = 1.0 if a.relation == "nearest" else -1.0
        if target is not None:
            for o in cands:
                g = box_gap(target.aabb, o.aabb)
                hits.append((sign * g, o, g, f"box gap {g:.2f} m from object {target.id}"))
        else:
            vp = ctx.viewpoint_pose(a.viewpoint, scope.session_id)
            frame = f"{a.viewpoint} position ({vp.x:.2f}, {vp.y:.2f})"
            for o in cands:
                d = math.hypot(o.centroid[0] - vp.x, o.centroid[1] - vp.y)
                hits.append((sign * d, o, d, f"{d:.2f} m from the {a.viewpoint}"))
    else:  # distance
        assert target is not None and second is not None
        distance_m = round(box_gap(target.aabb, second.aabb), 4)
        centroid_m = round(math.dist(target.centroid, second.centroid), 4)

    hits.sort(key=lambda h: (h[0], h[1].id))
    return SpatialQueryResult(
        scene_version=view.version,
        relation=a.relation,
        frame=frame,
        viewpoint=vp,
        target=tref,
        second=sref,
        distance_m=distance_m,
        centroid_distance_m=centroid_m,
        results=[
            SpatialHit(object=brief(o), value_m=None if v is None else round(v, 4), why=why)
            for _, o, v, why in hits[: a.limit]
        ],
    )
