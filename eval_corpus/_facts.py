"""What the case generator knows about a scene at one version: the active objects, the ids that
resolve to each ground-truth object, label counts, supports, rays that hit a target first, free
floor points the robot can reach, and the robot's left-to-right view."""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from scene_model import AABB, ObjectStatus, SceneModel, SceneObject

from ._floor import WALK_CLEARANCE_M, BoolGrid, FloorGrid
from ._scenes import EvalScene

Vec3 = tuple[float, float, float]


def ray_box(origin: Vec3, direction: Vec3, box: AABB) -> float | None:
    """Distance along the ray to the box (slab method), None when it misses."""
    t0, t1 = 0.0, math.inf
    for k in range(3):
        o, d = origin[k], direction[k]
        lo, hi = box.min[k], box.max[k]
        if abs(d) < 1e-12:
            if o < lo or o > hi:
                return None
            continue
        a, b = (lo - o) / d, (hi - o) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return None
    return t0


def first_hit(origin: Vec3, direction: Vec3, objects: tuple[SceneObject, ...]) -> SceneObject | None:
    best, hit = math.inf, None
    for o in objects:
        t = ray_box(origin, direction, o.aabb)
        if t is not None and t < best:
            best, hit = t, o
    return hit


def _norm(v: Vec3) -> Vec3:
    n = math.sqrt(sum(c * c for c in v))
    return (v[0] / n, v[1] / n, v[2] / n)


def r3(v: Vec3) -> Vec3:
    return (round(v[0], 3), round(v[1], 3), round(v[2], 3))


@dataclass
class Facts:
    scene: EvalScene
    version: int
    model: SceneModel = field(init=False)

    def __post_init__(self) -> None:
        self.model = self.scene.at(self.version)

    @cached_property
    def active(self) -> tuple[SceneObject, ...]:
        return self.model.active_objects

    @cached_property
    def real(self) -> tuple[SceneObject, ...]:
        """Active objects that are real (have a ground-truth object), ordered by id."""
        return tuple(o for o in self.active if self.scene.gt_of.get(o.id) is not None)

    def gt(self, obj: SceneObject) -> int | None:
        return self.scene.gt_of.get(obj.id)

    def gt_label(self, obj: SceneObject) -> str:
        gid = self.gt(obj)
        for g in self.scene.layout.objects:
            if g.id == gid:
                return g.label
        return obj.label

    def ids(self, obj: SceneObject) -> list[int]:
        """Every id that resolves to ``obj``: itself and the fragments merged into it (transitively)."""
        out = {obj.id}
        grew = True
        while grew:
            grew = False
            for m in self.model.merges:
                if m.survivor_id in out and m.absorbed_id not in out:
                    out.add(m.absorbed_id)
                    grew = True
        return sorted(out)

    def ids_of_label(self, label: str) -> list[int]:
        """Every id that resolves to an object the map labels ``label``."""
        return sorted({i for o in self.by_label.get(label, []) for i in self.ids(o)})

    def merged(self, obj: SceneObject) -> bool:
        return len(self.ids(obj)) > 1

    @cached_property
    def by_label(self) -> dict[str, list[SceneObject]]:
        out: dict[str, list[SceneObject]] = {}
        for o in self.active:
            out.setdefault(o.label, []).append(o)
        return out

    def count(self, label: str) -> int:
        return len(self.by_label.get(label, []))

    def unique(self) -> list[SceneObject]:
        """Real objects whose online label is unique in the map and matches the ground truth."""
        return [o for o in self.real if self.count(o.label) == 1 and o.label == self.gt_label(o)]

    def duplicated_labels(self, at_least: int = 2) -> list[str]:
        return sorted(
            lb
            for lb, objs in self.by_label.items()
            if len(objs) >= at_least and all(self.gt(o) for o in objs)
        )

    def confused(self) -> list[SceneObject]:
        """Real objects whose online label is wrong but whose candidates hold the true label."""
        return [
            o
            for o in self.real
            if o.label != self.gt_label(o) and any(c.label == self.gt_label(o) for c in o.candidate_labels)
        ]

    def on_top(self, support: SceneObject) -> list[SceneObject]:
        """Objects resting on ``support``: base within 12 cm of its top, centroid inside its footprint."""
        out = []
        for o in self.real:
            if o.id == support.id:
                continue
            c = o.centroid
            inside = (
                support.aabb.min[0] <= c[0] <= support.aabb.max[0]
                and support.aabb.min[1] <= c[1] <= support.aabb.max[1]
            )
            if inside and abs(o.aabb.min[2] - support.aabb.max[2]) < 0.12:
                out.append(o)
        return out

    def supports(self) -> list[SceneObject]:
        return [o for o in self.real if self.on_top(o)]

    def distance(self, a: SceneObject, b: SceneObject) -> float:
        return math.dist(a.centroid[:2], b.centroid[:2])

    @staticmethod
    def box_gap(a: SceneObject, b: SceneObject, xy_only: bool = False) -> float:
        """Distance between the two boxes, 3D or on the floor plan (0 when they touch or overlap)."""
        d2 = 0.0
        for k in range(2 if xy_only else 3):
            gap = max(a.aabb.min[k] - b.aabb.max[k], b.aabb.min[k] - a.aabb.max[k], 0.0)
            d2 += gap * gap
        return math.sqrt(d2)

    def ranked(
        self, objs: list[SceneObject], key: Callable[[SceneObject], float], n: int, margin: float
    ) -> list[SceneObject] | None:
        """The ``n`` smallest by ``key``, or None when the n-th and the next are within ``margin`` (the
        answer would depend on a measurement detail, not on the scene)."""
        order = sorted(objs, key=key)
        if len(order) < n:
            return None
        if len(order) > n and key(order[n]) - key(order[n - 1]) < margin:
            return None
        return order[:n]

    # -- grounding ----------------------------------------------------------------------------
    def ray_to(self, target: SceneObject, rng: random.Random) -> tuple[Vec3, Vec3] | None:
        """An operator-held controller ray (origin about 1.4 m high) whose first hit is ``target``."""
        room = self.scene.layout.room
        c = target.centroid
        for _ in range(60):
            ang = rng.uniform(0, 2 * math.pi)
            dist = rng.uniform(1.2, 3.5)
            ox, oy = c[0] + dist * math.cos(ang), c[1] + dist * math.sin(ang)
            if not (
                room.min[0] + 0.3 < ox < room.max[0] - 0.3 and room.min[1] + 0.3 < oy < room.max[1] - 0.3
            ):
                continue
            origin: Vec3 = (ox, oy, 1.4)
            if any(
                o.aabb.min[0] <= ox <= o.aabb.max[0] and o.aabb.min[1] <= oy <= o.aabb.max[1]
                for o in self.active
            ):
                continue
            size = target.aabb.size
            aim = (
                c[0] + rng.uniform(-0.15, 0.15) * size[0],
                c[1] + rng.uniform(-0.15, 0.15) * size[1],
                c[2] + rng.uniform(-0.15, 0.15) * size[2],
            )
            direction = _norm((aim[0] - ox, aim[1] - oy, aim[2] - 1.4))
            hit = first_hit(origin, direction, self.active)
            if hit is not None and hit.id == target.id:
                return r3(origin), r3(direction)
        return None

    # -- the floor the robot can reach ---------------------------------------------------------
    @cached_property
    def floor(self) -> FloorGrid:
        """The map's floor lattice around the obstacles (boxes starting below 1.2 m: furniture)."""
        box = self.model.bounds.aabb
        floor = self.model.bounds.floor_z
        rects = [
            (o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])
            for o in self.active
            if o.aabb.min[2] < floor + 1.2
        ]
        return FloorGrid.of(rects, (box.min[0], box.min[1]), (box.max[0], box.max[1]))

    @cached_property
    def robot_region(self) -> BoolGrid | None:
        """The walkable region the robot stands in (or steps into: within 1 m), None without a robot."""
        if self.model.robot is None:
            return None
        x, y, _ = self.model.robot.position
        return self.floor.region_near(WALK_CLEARANCE_M, x, y, within=1.0)

    @cached_property
    def robot_stands_free(self) -> bool:
        """Whether the robot's own position keeps ``WALK_CLEARANCE_M`` from every obstacle (a patrol
        ends back there; a mapper's camera path may pass closer to furniture than a robot could)."""
        if self.model.robot is None:
            return False
        x, y, _ = self.model.robot.position
        return self.floor.contains(self.floor.clearance >= WALK_CLEARANCE_M, x, y)

    def can_reach(self, x: float, y: float) -> bool:
        """Whether (x, y) lies on walkable floor connected to the robot (True when the map has no
        robot pose: nothing to check against)."""
        if self.model.robot is None:
            return True
        region = self.robot_region
        return region is not None and self.floor.contains(region, x, y)

    def can_reach_near(self, x: float, y: float, within: float) -> bool:
        """Whether walkable floor connected to the robot lies within ``within`` of (x, y) (a place by
        a wall, such as a door, is reached from beside it)."""
        if self.model.robot is None:
            return True
        region = self.robot_region
        return region is not None and bool(np.any(region & (self.floor.distances(x, y) <= within)))

    def free_floor_point(self, rng: random.Random, margin: float = 0.45) -> Vec3:
        room = self.scene.layout.room
        mapped = self.model.bounds.aabb  # a mapper's map covers only what it observed: stay inside both
        lo = (max(room.min[0], mapped.min[0]), max(room.min[1], mapped.min[1]))
        hi = (min(room.max[0], mapped.max[0]), min(room.max[1], mapped.max[1]))
        # a small real map (the ICL room: 1.5 m of observed floor in front of the furniture) has no
        # point 0.6 m inside the map and 0.45 m from every object: then tighter, in a second pass, so
        # the larger scenes' draws (first pass) stay as they were
        for inset, m in ((0.6, margin), (0.2, min(margin, 0.2))):
            for _ in range(500):
                x = rng.uniform(lo[0] + inset, hi[0] - inset)
                y = rng.uniform(lo[1] + inset, hi[1] - inset)
                if all(
                    not (
                        o.aabb.min[0] - m <= x <= o.aabb.max[0] + m
                        and o.aabb.min[1] - m <= y <= o.aabb.max[1] + m
                    )
                    for o in self.active
                ) and self.can_reach(x, y):
                    return (round(x, 2), round(y, 2), 0.0)
        raise RuntimeError(f"{self.scene.name}: no free floor point")

    def obstacle_point(self, rng: random.Random) -> tuple[Vec3, SceneObject]:
        big = [o for o in self.real if o.aabb.size[0] > 0.6 and o.aabb.size[1] > 0.5 and o.aabb.min[2] < 0.2]
        o = rng.choice(big)
        return (round(o.centroid[0], 2), round(o.centroid[1], 2), 0.0), o

    # -- the robot's view ---------------------------------------------------------------------
    def robot_frame(self, obj: SceneObject) -> tuple[float, float]:
        """(forward, left) of the object's centroid in the robot frame."""
        assert self.model.robot is not None
        px, py, _ = self.model.robot.position
        yaw = self.model.robot.yaw
        dx, dy = obj.centroid[0] - px, obj.centroid[1] - py
        return math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy

    def left_to_right(self, label: str) -> list[SceneObject] | None:
        """Instances of ``label`` in front of the robot, left to right; None if two are too close to order."""
        front = [o for o in self.by_label.get(label, []) if self.robot_frame(o)[0] > 0.3 and self.gt(o)]
        front.sort(key=lambda o: -self.robot_frame(o)[1])
        lat = [self.robot_frame(o)[1] for o in front]
        if len(front) < 2 or any(a - b < 0.35 for a, b in itertools.pairwise(lat)):
            return None
        return front

    def robot_distance(self, obj: SceneObject) -> float:
        assert self.model.robot is not None
        return math.dist(obj.centroid[:2], self.model.robot.position[:2])

    def nearest_to_robot(self, label: str) -> SceneObject | None:
        objs = sorted((o for o in self.by_label.get(label, []) if self.gt(o)), key=self.robot_distance)
        if len(objs) >= 2 and self.robot_distance(objs[1]) - self.robot_distance(objs[0]) > 0.4:
            return objs[0]
        return None

    def approachable(self, obj: SceneObject, standoff: float = 1.2, radius: float = 0.4) -> bool:
        """True when some floor point ``standoff`` from the object's box is free of obstacles and
        connected to the robot."""
        room = self.scene.layout.room
        hx, hy = obj.aabb.size[0] / 2, obj.aabb.size[1] / 2
        for k in range(16):
            a = 2 * math.pi * k / 16
            dx, dy = math.cos(a), math.sin(a)
            reach = min(
                hx / abs(dx) if abs(dx) > 1e-9 else math.inf, hy / abs(dy) if abs(dy) > 1e-9 else math.inf
            )
            x, y = obj.centroid[0] + (reach + standoff) * dx, obj.centroid[1] + (reach + standoff) * dy
            if not (
                room.min[0] + radius + 0.2 < x < room.max[0] - radius - 0.2
                and room.min[1] + radius + 0.2 < y < room.max[1] - radius - 0.2
            ):
                continue
            blocked = any(
                o.aabb.min[2] < 1.2
                and o.aabb.min[0] - radius - 0.1 < x < o.aabb.max[0] + radius + 0.1
                and o.aabb.min[1] - radius - 0.1 < y < o.aabb.max[1] + radius + 0.1
                for o in self.active
            )
            if not blocked and self.can_reach(x, y):
                return True
        return False

    @cached_property
    def reachable(self) -> tuple[SceneObject, ...]:
        """Real objects the robot can approach at the default standoff (navigation / mission targets)."""
        return tuple(o for o in self.real if self.approachable(o))

    def worst_quality(self) -> list[SceneObject]:
        return sorted(
            (o for o in self.real if o.quality.psnr_db is not None), key=lambda o: o.quality.psnr_db or 0.0
        )

    def status(self, object_id: int) -> ObjectStatus | None:
        o = self.model.object(object_id)
        return o.status if o else None
