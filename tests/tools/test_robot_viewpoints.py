"""Inspect / reinspect viewpoints (``tools._viewpoints``): an object is viewed from its free side, from
nearer or farther than the mission's standoff when that one is blocked (as far as the camera still
resolves it), facing it, in the camera's image and with a line of sight on the map.

The first two scenes fail on the fixed-standoff planner this replaced: it tried 0.9 m only (refusing
an object against a wall boxed in at that distance) and took the robot-side pose even when a tall
object stood between it and the target."""

from __future__ import annotations

import itertools
import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from scene_model import AABB, RobotPose, SceneBounds, SceneModel, SceneObject, SceneStore, open_store
from tools import ProposalResult, ToolConfig, ToolContext, execute
from tools._boxes import footprint_distance
from tools._config import CameraSpec, ViewpointConfig
from tools._types import Pose2D
from tools._viewpoints import in_image, sample_points, segment_hits_box, standoff_range
from tools.robots import AdapterGateway, SimAdapter

sys.path.insert(0, str(Path(__file__).parent))

from robot_peers import box
from scene_fixture import FAST

R = FAST.safety.robot_radius_m
CAM = FAST.viewpoints.camera


def _scene(objs: list[SceneObject], robot: tuple[float, float], size: tuple[float, float]) -> SceneModel:
    return SceneModel(
        version=1,
        timestamp=1.0,
        bounds=SceneBounds(aabb=AABB(min=(0.0, 0.0, 0.0), max=(size[0], size[1], 3.0))),
        robot=RobotPose(position=(robot[0], robot[1], 0.0), yaw=0.0, timestamp=1.0),
        objects=tuple(objs),
    )


def _ctx(tmp_path: Path, scene: SceneModel) -> tuple[ToolContext, SceneStore]:
    store = open_store(f"sqlite:///{tmp_path / 'vp.db'}")
    store.publish(scene)
    assert scene.robot is not None
    p = scene.robot.position
    robot = AdapterGateway(SimAdapter(Pose2D(x=p[0], y=p[1], yaw=0.0)))
    return ToolContext(store, FAST, robot=robot), store


def _sees_reference(eye: tuple[float, float, float], target: SceneObject, others: list[SceneObject]) -> bool:
    """Brute force: some sample point of the target whose sight line, sampled every 5 mm up to where it
    enters the target's box, stays outside every other box (boxes holding the point excepted)."""
    for p in sample_points(target.aabb):
        n = max(2, int(math.dist(eye, p) / 0.005))
        pts = [tuple(eye[i] + (p[i] - eye[i]) * k / n for i in range(3)) for k in range(n + 1)]
        inside = [all(target.aabb.min[i] <= q[i] <= target.aabb.max[i] for i in range(3)) for q in pts]
        stop = inside.index(True) if True in inside else len(pts)
        blockers = [o for o in others if not all(o.aabb.min[i] <= p[i] <= o.aabb.max[i] for i in range(3))]
        if not any(
            all(o.aabb.min[i] <= q[i] <= o.aabb.max[i] for i in range(3))
            for q in pts[:stop]
            for o in blockers
        ):
            return True
    return False


def _check_views(
    ctx: ToolContext, scene: SceneModel, oid: int, mission: str
) -> list[tuple[float, float, float]]:
    """Plan the mission; every view is free floor, faces the target, sees it (reference) and is no
    farther than the camera resolves it. Returns (x, y, standoff) per view."""
    r = execute(ctx, "start_mission", {"mission": mission, "target_ids": [oid]})
    assert isinstance(r, ProposalResult)
    target = next(o for o in scene.objects if o.id == oid)
    others = [o for o in scene.objects if o.id != oid]
    preferred = 1.2 if mission == "inspect" else 0.9
    top = standoff_range(target, preferred, FAST.viewpoints)[-1]
    out = []
    for w in r.proposal.waypoints:
        x, y = w.pose.x, w.pose.y
        assert R <= x <= scene.bounds.aabb.max[0] - R and R <= y <= scene.bounds.aabb.max[1] - R
        assert all(footprint_distance(o.aabb, x, y) >= R for o in scene.objects), (x, y)
        face = math.atan2(target.centroid[1] - y, target.centroid[0] - x)
        assert abs(math.remainder(w.pose.yaw - face, 2 * math.pi)) < 1e-6
        assert (
            w.standoff_m is not None and FAST.viewpoints.min_standoff_m - 1e-6 <= w.standoff_m <= top + 1e-6
        )
        assert footprint_distance(target.aabb, x, y) == pytest.approx(w.standoff_m, abs=1e-3)
        assert _sees_reference((x, y, CAM.height_m), target, others), (x, y)
        out.append((x, y, w.standoff_m))
    return out


def test_an_object_against_the_wall_boxed_in_at_the_standoff_is_viewed_from_its_free_side(
    tmp_path: Path,
) -> None:
    # a backpack against the north wall between two tall cabinets, a coffee table in front of it: no
    # free floor 0.9 m from it in any direction (the old planner refused it); the camera resolves it
    # from farther, past the table or the cabinets' corners
    objs = [
        box(1, "backpack", (2.75, 4.5, 0.0), (3.25, 4.9, 0.6)),
        box(2, "cabinet", (1.6, 4.4, 0.0), (2.5, 5.0, 2.0)),
        box(3, "cabinet", (3.5, 4.4, 0.0), (4.4, 5.0, 2.0)),
        box(4, "coffee table", (2.0, 3.3, 0.0), (4.0, 4.1, 0.4)),
    ]
    scene = _scene(objs, (3.0, 1.0), (6.0, 5.0))
    ctx, store = _ctx(tmp_path, scene)
    try:
        for mission in ("reinspect", "inspect"):
            views = _check_views(ctx, scene, 1, mission)
            assert views
            assert all(s > 0.9 for _x, _y, s in views)  # farther than the blocked standoff
    finally:
        store.close()


def test_no_view_looks_through_another_object(tmp_path: Path) -> None:
    # a tall narrow pillar between the plant and the robot: the robot-side pose 0.9 m from the plant is
    # free floor, but the pillar hides the plant from it
    objs = [
        box(1, "plant", (2.8, 2.8, 0.0), (3.2, 3.2, 0.8)),
        box(2, "pillar", (2.9, 2.3, 0.0), (3.1, 2.5, 2.0)),
    ]
    scene = _scene(objs, (3.0, 0.5), (6.0, 6.0))
    ctx, store = _ctx(tmp_path, scene)
    try:
        views = _check_views(ctx, scene, 1, "reinspect")
        assert len(views) == 3
        # spread around the plant: at least the configured separation apart, seen from the plant
        angles = [math.atan2(y - 3.0, x - 3.0) for x, y, _ in views]
        for i in range(3):
            for j in range(i):
                gap = abs(math.remainder(angles[i] - angles[j], 2 * math.pi))
                assert gap >= math.radians(FAST.viewpoints.min_separation_deg) - 1e-6
    finally:
        store.close()


def test_a_walled_in_object_is_refused_with_a_typed_error(tmp_path: Path) -> None:
    objs = [
        box(1, "vase", (2.9, 2.9, 0.0), (3.1, 3.1, 0.5)),
        box(2, "wall", (2.0, 2.0, 0.0), (4.0, 2.1, 2.5)),
        box(3, "wall", (2.0, 3.9, 0.0), (4.0, 4.0, 2.5)),
        box(4, "wall", (2.0, 2.0, 0.0), (2.1, 4.0, 2.5)),
        box(5, "wall", (3.9, 2.0, 0.0), (4.0, 4.0, 2.5)),
    ]
    ctx, store = _ctx(tmp_path, _scene(objs, (0.8, 0.8), (6.0, 6.0)))
    try:
        from tools import ToolError

        with pytest.raises(ToolError) as e:
            execute(ctx, "start_mission", {"mission": "reinspect", "target_ids": [1]})
        assert e.value.code in ("no_free_goal", "no_path") and e.value.field == "target_ids.0"
        assert ctx.proposals.list() == []
    finally:
        store.close()


def test_standoffs_reach_as_far_as_the_camera_resolves_the_object() -> None:
    vc = ViewpointConfig()
    f = vc.camera.focal_px
    cup = box(1, "cup", (0.0, 0.0, 0.0), (0.08, 0.08, 0.1))
    sofa = box(2, "sofa", (0.0, 0.0, 0.0), (2.0, 0.9, 0.8))
    small = standoff_range(cup, 0.9, vc)
    assert small[0] == vc.min_standoff_m and small[-1] == pytest.approx(0.9)  # never beyond the mission's
    big = standoff_range(sofa, 0.9, vc)
    assert big[-1] == pytest.approx(
        min(vc.max_standoff_m, f * 2.0 / vc.min_object_px - 1.0), abs=vc.standoff_step_m
    )
    assert 0.9 in big and all(
        b - a == pytest.approx(vc.standoff_step_m)
        for a, b in itertools.pairwise(big)
        if b != 0.9 and a != 0.9
    )


def test_in_image_matches_the_rendered_camera() -> None:
    """The planner's projection against the robot camera's own pose (``tools.robots._camera``:
    ``camera_pose``, what the peers render with) and pinhole intrinsics, on random points."""
    cam_mod = pytest.importorskip("tools.robots._camera")
    cfg = cam_mod.CameraConfig()
    K = cfg.intrinsics()
    rng = random.Random(3)
    agree = 0
    for _ in range(400):
        x, y, yaw = rng.uniform(0, 5), rng.uniform(0, 5), rng.uniform(-math.pi, math.pi)
        p = (x + rng.uniform(-3, 3), y + rng.uniform(-3, 3), rng.uniform(0, 2))
        T = cam_mod.camera_pose(x, y, yaw, cfg)
        v = np.linalg.inv(T) @ np.array([*p, 1.0])
        ref = bool(v[2] > 0.05) and 0 <= K.fx * v[0] / v[2] + (K.width / 2) <= K.width
        ref = ref and 0 <= K.fy * v[1] / v[2] + (K.height / 2) <= K.height
        got = in_image((x, y, cfg.height_m), yaw, p, CameraSpec(**cfg.model_dump()))
        agree += got == ref
    assert agree >= 398  # points exactly on the image border may round either way


def test_segment_box_test_matches_dense_sampling() -> None:
    rng = random.Random(7)
    for _ in range(200):
        lo = tuple(rng.uniform(-1, 1) for _ in range(3))
        hi = tuple(v + rng.uniform(0.05, 1) for v in lo)
        b = AABB(min=lo, max=hi)
        a = tuple(rng.uniform(-2, 2) for _ in range(3))
        c = tuple(rng.uniform(-2, 2) for _ in range(3))
        t_max = rng.choice([1.0, rng.uniform(0.2, 1.0)])
        n = 1500
        ref = any(
            all(lo[i] - 1e-9 <= a[i] + (c[i] - a[i]) * t_max * k / n <= hi[i] + 1e-9 for i in range(3))
            for k in range(n + 1)
        )
        got = segment_hits_box(a, c, b, t_max)  # type: ignore[arg-type]
        if got != ref:  # only a graze thinner than one sample step may differ
            assert got and not ref


def test_views_stand_on_free_cells_of_the_robots_component(tmp_path: Path) -> None:
    """On the corpus living room the backpack against the north wall is seen from 1.7 m; that pose once
    lay on the inflation's edge, and the robot standing there "escaped" to a pocket beside the backpack
    (a second view 0.4 m from it) it could not leave: every later request was refused no_path."""
    from tools._planning import grid_for

    root = Path(__file__).resolve().parents[2]
    lines = (root / "eval_corpus" / "scenes" / "living_room" / "versions.jsonl").read_text().splitlines()
    last = SceneModel.model_validate_json([x for x in lines if x.strip()][-1])
    scene = last.model_copy(
        update={
            "version": 1,
            "objects": last.active_objects,
            "merges": (),
            "splits": (),
            "scene_id": "default",
        }
    )
    store = open_store(f"sqlite:///{tmp_path / 'lr.db'}")
    store.publish(scene)
    try:
        for start in ((1.0, 0.75), (3.0, 1.0), (4.5, 4.0)):
            ctx = ToolContext(
                store, FAST, robot=AdapterGateway(SimAdapter(Pose2D(x=start[0], y=start[1], yaw=0.0)))
            )
            grid = grid_for(ctx.view(), FAST)
            home = int(grid.labels[grid.cell(*start)])
            assert home != 0
            for oid in (9, 18):  # the backpack and the trash can against the north wall
                r = execute(ctx, "start_mission", {"mission": "reinspect", "target_ids": [oid]})
                assert isinstance(r, ProposalResult)
                for w in r.proposal.waypoints:
                    cell = grid.cell(w.pose.x, w.pose.y)
                    assert grid.is_free(cell) and int(grid.labels[cell]) == home, (oid, start, w.pose)
    finally:
        store.close()


def test_a_narrow_free_stretch_is_found_from_every_bearing() -> None:
    """The corpus living room's backpack (against the north wall) is seen only from a narrow stretch of
    the robot's floor 1.8 m away. The directions tried are counted from the robot's side, so with 36 of
    them (10 degrees apart) that stretch fell between two directions from about one start bearing in ten
    and the mission was refused ``no_path`` (seen in the robot loop on sim and ROS 2). Finer directions
    are tried before refusing: a view from every bearing. Fails on the old planner."""
    import tools._viewpoints as vp
    from tools._errors import NoFreeGoalError, NoPathError
    from tools._planning import grid_for
    from tools._view import SceneView

    root = Path(__file__).resolve().parents[2]
    lines = (root / "eval_corpus" / "scenes" / "living_room" / "versions.jsonl").read_text().splitlines()
    view = SceneView(SceneModel.model_validate_json([x for x in lines if x.strip()][-1]))
    cfg = ToolConfig()  # the robot loop's planner (FAST's coarser grid has other stretches)
    grid = grid_for(view, cfg)
    home = int(grid.labels[grid.cell(3.0, 1.0)])  # the floor the robot drives on

    def on_home(p: Pose2D) -> bool:
        c = grid.cell(p.x, p.y)
        return grid.is_free(c) and int(grid.labels[c]) == home

    bag = view.by_id[9]
    cx, cy = bag.centroid[0], bag.centroid[1]

    def refused(bearings: range, first: bool = False) -> list[int]:
        out: list[int] = []
        for deg in bearings:
            if first and out:
                break
            a = math.radians(deg)
            start = Pose2D(x=cx + 3 * math.cos(a), y=cy + 3 * math.sin(a), yaw=0.0)
            try:
                got = vp.viewpoints(bag, 0.9, view, cfg, start, count=3, accept=on_home)
            except (NoPathError, NoFreeGoalError):
                out.append(deg)
                continue
            assert got and all(on_home(v.pose) for v in got)
            assert all(vp.sees((v.pose.x, v.pose.y, 1.0), v.pose.yaw, bag, [], CAM) for v in got)
        return out

    assert refused(range(0, 360, 3)) == []
    old = vp._REFINE
    try:
        vp._REFINE = (1,)  # the directions of the old planner only: some bearings miss the stretch
        assert refused(range(0, 360, 3), first=True)
    finally:
        vp._REFINE = old


def test_a_reinspect_takes_no_view_where_the_robot_already_stands(tmp_path: Path) -> None:
    """A reinspect mission's views are new ones: with the robot standing at the view the planner would
    take first and facing the object (the map has fused what the camera sees there), no view is within
    0.3 m of it; facing away (the camera has not seen it from there) it is taken; where the robot's spot
    is the only view, the reinspect takes it (no refusal). Fails without ``avoid``."""
    from tools._context import SceneView
    from tools._viewpoints import viewpoints

    plant = box(1, "plant", (2.8, 2.8, 0.0), (3.2, 3.2, 0.8))
    far = _scene([plant], (3.0, 0.5), (6.0, 6.0))
    first = viewpoints(plant, 0.9, SceneView(far), FAST, Pose2D(x=3.0, y=0.5, yaw=0.0), count=3)[0].pose
    for yaw, new in ((first.yaw, True), (first.yaw + math.pi, False)):
        scene = _scene([plant], (first.x, first.y), (6.0, 6.0))
        assert scene.robot is not None
        scene = scene.model_copy(update={"robot": scene.robot.model_copy(update={"yaw": yaw})})
        store = open_store(f"sqlite:///{tmp_path / f'vp{new}.db'}")
        store.publish(scene)
        ctx = ToolContext(
            store, FAST, robot=AdapterGateway(SimAdapter(Pose2D(x=first.x, y=first.y, yaw=yaw)))
        )
        try:
            re = _check_views(ctx, scene, 1, "reinspect")
            near = min(math.hypot(x - first.x, y - first.y) for x, y, _ in re)
            assert len(re) == 3 and (near > 0.3 if new else near < 1e-6), (yaw, re)
        finally:
            store.close()
    here = Pose2D(x=first.x, y=first.y, yaw=first.yaw)
    only = viewpoints(
        plant,
        0.9,
        SceneView(_scene([plant], (first.x, first.y), (6.0, 6.0))),
        FAST,
        here,
        count=3,
        accept=lambda p: math.hypot(p.x - here.x, p.y - here.y) < 0.05,
        avoid=here,
    )
    assert len(only) == 1 and math.hypot(only[0].pose.x - here.x, only[0].pose.y - here.y) < 0.05
