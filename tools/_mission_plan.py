"""The goals of a robot tool call, and re-planning them at the gate.

``plan`` turns a ``navigate_to`` / ``start_mission`` call into (mission, targets, waypoints) against one
scene snapshot: every goal is on free floor (``tools._geometry``) and every leg is a collision-free
path on the occupancy grid (``tools._planning``). ``revalidate_proposal`` re-plans a pending proposal
against the newest snapshot when the operator accepts it (the confirmation gate calls it).
"""

from __future__ import annotations

import math
from typing import Any

from ._args import NavigateToArgs, StartMissionArgs
from ._context import ToolContext
from ._errors import (
    NoPathError,
    NotLocalizedError,
    ProposalStateError,
    UnknownSceneVersionError,
    UnresolvableObjectError,
)
from ._geometry import check_floor_point, standoff_goal
from ._planning import grid_for, plan_path, reachable, start_cells
from ._results import PathPoint, Proposal, Waypoint
from ._types import Pose2D, ResolvedRef
from ._view import SceneView
from ._viewpoints import viewpoints

_INSPECT_VIEWS = 3
_REINSPECT_STANDOFF_M = 0.9


class _Legs:
    """Plans the legs of a proposal on the occupancy grid: robot -> goal 1 -> goal 2 -> ..."""

    def __init__(self, ctx: ToolContext, view: SceneView) -> None:
        start = ctx.robot.pose()
        if start is None:
            raise NoPathError("the robot's pose is unknown; no path can be planned")
        self.grid = grid_for(view, ctx.config)
        self.cfg = ctx.config.planner
        self.cur = start
        self.starts, _ = start_cells(self.grid, start, self.cfg.escape_m)

    def reachable(self, p: Pose2D) -> bool:
        return reachable(self.grid, self.starts, p.x, p.y)

    def on_free_cell(self, p: Pose2D) -> bool:
        """Stricter than ``reachable`` for viewpoints: the pose's own grid cell is free (outside the
        inflation) and in the component the robot drives in. A pose on the inflation's edge is
        reached from a neighbouring cell, but the robot standing there would start its next leg by
        "escaping" to whichever component is nearest within ``escape_m``: possibly across furniture,
        into a pocket it cannot leave."""
        cell = self.grid.cell(p.x, p.y)
        return self.grid.is_free(cell) and int(self.grid.labels[cell]) in self.starts

    def leg(self, goal: Pose2D, field: str) -> tuple[list[PathPoint], float]:
        """The via points and length of a collision-free leg from the last goal to ``goal``."""
        try:
            path = plan_path(self.grid, self.cur, (goal.x, goal.y), self.cfg)
        except NoPathError as exc:
            raise NoPathError(exc.reason, field=field) from None
        self.cur = goal
        self.starts, _ = start_cells(self.grid, goal, self.cfg.escape_m)  # later legs start here
        return [PathPoint(x=x, y=y) for x, y in path.points[1:-1]], round(path.length_m, 4)

    def point_goal(self, point: list[float], field: str, note: str) -> Waypoint:
        """A floor goal, facing along the last segment of its path."""
        prev = self.cur
        tmp = Pose2D(x=point[0], y=point[1], yaw=0.0)
        via, length = self.leg(tmp, field)
        ax, ay = (via[-1].x, via[-1].y) if via else (prev.x, prev.y)
        yaw = (
            math.atan2(point[1] - ay, point[0] - ax)
            if math.hypot(point[0] - ax, point[1] - ay) > 1e-9
            else prev.yaw
        )
        pose = Pose2D(x=point[0], y=point[1], yaw=yaw)
        self.cur = pose
        return Waypoint(pose=pose, note=note, path=via, path_length_m=length)

    def object_goal(self, pose: Pose2D, field: str, **kw: Any) -> Waypoint:
        via, length = self.leg(pose, field)
        return Waypoint(pose=pose, path=via, path_length_m=length, **kw)


def plan(
    ctx: ToolContext, view: SceneView, tool_name: str, args: NavigateToArgs | StartMissionArgs
) -> tuple[str, list[ResolvedRef], list[Waypoint]]:
    """(mission, targets, waypoints) for a robot tool call against ``view``; raises ToolErrors.

    Every goal is on free floor and reachable: each leg is planned on the occupancy grid
    (``tools._planning``) and carried as the waypoint's ``path``; ``NoPathError`` when there is none.
    """
    stats = view.scene.mapper
    if not stats.localized:  # the proposal and the gate's re-validation both plan here
        raise NotLocalizedError(
            f"the map is not localized (scene version {view.version}, {stats.localization_state}): robot "
            "goals are refused until localization recovers"
        )
    start = ctx.robot.pose()
    cfg = ctx.config
    if isinstance(args, NavigateToArgs):
        if args.object_id is not None:
            obj, ref = ctx.resolve(view, args.object_id)
            legs = _Legs(ctx, view)
            goal = standoff_goal(obj, args.standoff_m, view, cfg, start, accept=legs.reachable)
            wp = legs.object_goal(
                goal, "object_id", target=ref, standoff_m=args.standoff_m, note=f"face {obj.label} {obj.id}"
            )
            return "navigate", [ref], [wp]
        if args.point is not None:
            check_floor_point(args.point, view, cfg, field="point")
            return "navigate", [], [_Legs(ctx, view).point_goal(args.point, "point", "floor point")]
        assert args.place is not None
        point = ctx.place_point(args.place)
        check_floor_point(point, view, cfg, field="place", check_z=False)  # a place may be an object's
        return "navigate", [], [_Legs(ctx, view).point_goal(point, "place", f"place '{args.place}'")]
    refs: list[ResolvedRef] = []
    objs = []
    for i, oid in enumerate(args.target_ids):
        obj, ref = ctx.resolve(view, oid, field=f"target_ids.{i}")
        refs.append(ref)
        objs.append(obj)
    legs = _Legs(ctx, view)
    waypoints: list[Waypoint] = []
    cur = start
    for i, (obj, ref) in enumerate(zip(objs, refs, strict=True)):
        field = f"target_ids.{i}"
        if args.mission in ("approach", "patrol"):
            goal = standoff_goal(
                obj, cfg.default_standoff_m, view, cfg, cur, field=field, accept=legs.reachable
            )
            waypoints.append(
                legs.object_goal(
                    goal,
                    field,
                    target=ref,
                    standoff_m=cfg.default_standoff_m,
                    note=f"{args.mission} {obj.label} {obj.id}",
                )
            )
            cur = goal
        else:
            standoff = cfg.default_standoff_m if args.mission == "inspect" else _REINSPECT_STANDOFF_M
            # a reinspect's views are new ones: not where the robot stands seeing it (the map has that view)
            views = viewpoints(
                obj,
                standoff,
                view,
                cfg,
                cur,
                count=_INSPECT_VIEWS,
                field=field,
                accept=legs.on_free_cell,
                avoid=start if args.mission == "reinspect" and i == 0 else None,
            )
            for k, v in enumerate(views):
                waypoints.append(
                    legs.object_goal(
                        v.pose,
                        field,
                        target=ref,
                        standoff_m=round(v.standoff_m, 3),
                        note=f"{args.mission} {obj.label} {obj.id}: view {k + 1}/{len(views)}",
                    )
                )
            cur = views[-1].pose
    if args.mission == "patrol" and start is not None:
        home, note = _home(legs, start)
        waypoints.append(legs.object_goal(home, "target_ids", note=note))
    return args.mission, refs, waypoints


def _home(legs: _Legs, start: Pose2D) -> tuple[Pose2D, str]:
    """Where a patrol ends: the robot's start pose, or, when the robot started within its radius of
    furniture or the map edge (a goal there is refused), the nearest free floor within the planner's
    escape distance of it that the last leg can reach (the cell a plan from the start escapes to)."""
    grid = legs.grid
    clear, _hit = grid.point_clearance(start.x, start.y)
    if clear >= grid.radius - 1e-9:
        return start, "back to the start"
    cells, _escaped = start_cells(grid, start, legs.cfg.escape_m)  # NoPathError: boxed in
    ok = [c for label, c in cells.items() if label in legs.starts]
    if not ok:
        raise NoPathError(
            f"the patrol cannot end at its start ({start.x:.2f}, {start.y:.2f}): the free floor next to it "
            "is not reachable from the last goal",
            field="target_ids",
        )
    best = min(ok, key=lambda c: math.dist(grid.center(c), (start.x, start.y)))
    x, y = grid.center(best)
    d = math.hypot(x - start.x, y - start.y)
    return Pose2D(x=x, y=y, yaw=start.yaw), f"back next to the start ({d:.2f} m from it, on free floor)"


def replan(ctx: ToolContext, p: Proposal) -> tuple[list[Waypoint], list[ResolvedRef], list[str], int]:
    """Recompute a proposal against the newest scene (the gate's re-validation); notes list redirects."""
    view = ctx.view()
    model = NavigateToArgs if p.tool == "navigate_to" else StartMissionArgs
    args = model.model_validate(p.arguments)
    _, refs, waypoints = plan(ctx, view, p.tool, args)
    check_same_targets(ctx, p, refs, view)
    notes = []
    for old, new in zip(p.targets, refs, strict=True):
        if old.resolved_id != new.resolved_id:
            notes.append(
                f"object {old.resolved_id} was merged into {new.resolved_id} after version {p.scene_version}; "
                f"the goal now faces {new.resolved_id}"
            )
    return waypoints, refs, notes, view.version


def _target_field(p: Proposal, i: int) -> str:
    return "object_id" if p.tool == "navigate_to" else f"target_ids.{i}"


def check_same_targets(ctx: ToolContext, p: Proposal, refs: list[ResolvedRef], view: SceneView) -> None:
    """The objects a proposal now goes to are the ones the operator was shown: raises
    ``UnresolvableObjectError`` when a target's id now names a different object (first seen after
    the one shown: the id was given to a new object) or the map relabelled it since the proposal
    (the operator agreed to "the chair 12"; 12 is now a table: ask again). A merge redirect is
    checked by the lineage, not here. The shown objects are read from the store at the proposal's
    version; when that version is no longer stored the check cannot be made and the proposal is
    re-asked too."""
    if view.version == p.scene_version or not refs:
        return
    try:
        shown = ctx.view(p.scene_version)
    except UnknownSceneVersionError as exc:
        raise UnresolvableObjectError(
            f"the map version {p.scene_version} the proposal was made on is no longer stored, so its "
            f"targets cannot be checked ({exc.reason}); ask again",
            field=_target_field(p, 0),
        ) from None
    for i, (old, new) in enumerate(zip(p.targets, refs, strict=True)):
        if old.resolved_id != new.resolved_id:
            continue  # redirected through a merge, reported as such
        was, now = shown.by_id.get(old.resolved_id), view.by_id.get(new.resolved_id)
        if was is None or now is None:
            continue
        if now.first_seen > was.first_seen:
            raise UnresolvableObjectError(
                f"object {now.id} is not the {was.label} you were shown: that one left the map after "
                f"version {p.scene_version} and its id now names another object ({now.label}) first seen "
                "later",
                field=_target_field(p, i),
            )
        if now.label != was.label:
            raise UnresolvableObjectError(
                f"object {now.id} was relabelled from {was.label} to {now.label} after version "
                f"{p.scene_version}; confirm the {now.label} again",
                field=_target_field(p, i),
            )


def revalidate_proposal(ctx: ToolContext, proposal_id: str) -> tuple[Proposal, list[str]]:
    """Re-plan a pending proposal against the newest Scene Model (for the gate).

    Targets absorbed by a merge are redirected to their survivor (reported in the returned
    notes) and the goal poses are recomputed. A removed target, a target whose id now names
    another object or whose label changed (``check_same_targets``), or a goal that is no longer
    free raises the matching ``ToolError``; the proposal is then left unchanged.
    """
    p = ctx.proposals.get(proposal_id)
    if p.status != "pending":
        raise ProposalStateError(f"proposal {proposal_id} is {p.status}", field="proposal_id")
    waypoints, targets, notes, version = replan(ctx, p)
    updated = ctx.proposals.update(proposal_id, waypoints=waypoints, targets=targets, scene_version=version)
    return updated, notes
