"""Seeded generator of the four evaluation scenes: a ground-truth layout and the online Scene Model
versions that a mapper would publish while exploring it (partial boxes, label confusions, fragments
that merge, ghosts that are removed, relabels and one split per scene).

Everything is a pure function of the recipe and its seed; ``write_scenes`` writes the committed files.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scene_model import (
    AABB,
    ColorAttribute,
    LabelCandidate,
    LayoutObject,
    MapperStats,
    MergeEvent,
    NamedPlace,
    ObjectQuality,
    ObjectStatus,
    Primitive,
    RobotPose,
    SceneBounds,
    SceneLayout,
    SceneModel,
    SceneObject,
    SplitEvent,
    dominant_color,
    with_attributes,
)
from scene_model._attributes import linear_to_srgb

from ._classes import CLASSES, COLORS
from ._floor import WALK_CLEARANCE_M, FloorGrid, Rect
from ._scenes import SceneMeta, write_scene

N_VERSIONS = 12
# The floor stays walkable (``_floor``): an object is placed only where the cells keeping
# ``WALK_CLEARANCE_M`` from every placed footprint and wall stay one connected region (up to pockets of
# ``_POCKET_CELLS``) that reaches every named place; the robot's pose at each version stands in that
# region with ``ROBOT_CLEARANCE_M`` to spare, so it is never boxed in by furniture.
ROBOT_CLEARANCE_M = 0.5
_POCKET_CELLS = 50  # floor cut off from the rest: only in pockets up to 0.5 m^2


def walkable(
    rects: list[Rect], width: float, depth: float, places: tuple[tuple[float, float], ...] = ()
) -> bool:
    """Whether the floor around ``rects`` is one region a robot can cross: the cells keeping
    ``WALK_CLEARANCE_M`` form one connected region besides pockets of at most ``_POCKET_CELLS``, and
    every place has that region within 0.5 m."""
    grid = FloorGrid.of(rects, (0.0, 0.0), (width, depth))
    labels, sizes = grid.regions(WALK_CLEARANCE_M)
    if len(sizes) == 0 or np.sort(sizes)[-2:-1].sum() > _POCKET_CELLS:
        return False
    main = labels == int(np.argmax(sizes)) + 1
    # a place by a wall (a door) is reached from the region's cells beside it
    return all(bool(np.any(main & (grid.distances(px, py) <= 0.5))) for px, py in places)


def free_standing_point(
    rects: list[Rect], width: float, depth: float, near: tuple[float, float]
) -> tuple[float, float]:
    """The lattice point closest to ``near`` that keeps ``ROBOT_CLEARANCE_M`` from every footprint
    and wall, in the largest connected region of such points. Deterministic: ties go to the lower row,
    then the lower column."""
    grid = FloorGrid.of(rects, (0.0, 0.0), (width, depth))
    labels, sizes = grid.regions(ROBOT_CLEARANCE_M)
    if len(sizes) == 0:
        raise RuntimeError("no free floor for the robot in a generated scene")
    dist = np.where(labels == int(np.argmax(sizes)) + 1, grid.distances(*near), np.inf)
    r, c = np.unravel_index(int(np.argmin(dist)), dist.shape)
    return _r(float(grid.xs[c])), _r(float(grid.ys[r]))


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str
    room: tuple[float, float, float]  # width (x), depth (y), height (z), metres
    counts: tuple[tuple[str, int], ...]
    places: tuple[tuple[str, float, float], ...]  # name, x, y (on the floor)
    seed: int
    merges: int = 12
    ghosts: int = 6
    relabels: int = 6
    confusions: int = 4  # objects whose label stays wrong (the true label is a candidate)
    moves: int = 2  # objects moved across the room between two versions (same id, new place)
    undone_merges: int = 1  # two different objects merged by mistake, later split back apart
    reuses: int = 2  # removed ghosts whose id the mapper gives to a new object later (id reuse)


RECIPES: tuple[Recipe, ...] = (
    Recipe(
        "living_room",
        "a living room with a dining corner",
        (8.0, 6.0, 2.7),
        (
            ("sofa", 1),
            ("armchair", 2),
            ("coffee table", 1),
            ("side table", 2),
            ("tv stand", 1),
            ("tv", 1),
            ("bookshelf", 2),
            ("plant", 3),
            ("lamp", 3),
            ("table", 1),
            ("chair", 5),
            ("cup", 5),
            ("book", 8),
            ("vase", 2),
            ("bottle", 2),
            ("laptop", 1),
            ("box", 2),
            ("ball", 1),
            ("trash can", 1),
            ("backpack", 1),
        ),
        (("door", 0.4, 3.0), ("window", 7.6, 3.0), ("charging dock", 0.6, 0.6)),
        seed=101,
    ),
    Recipe(
        "office",
        "an open-plan office with a meeting table",
        (12.0, 9.0, 3.0),
        (
            ("desk", 8),
            ("chair", 10),
            ("monitor", 8),
            ("keyboard", 6),
            ("laptop", 4),
            ("cabinet", 4),
            ("bookshelf", 3),
            ("plant", 4),
            ("printer", 2),
            ("trash can", 4),
            ("whiteboard", 2),
            ("table", 2),
            ("cup", 6),
            ("bottle", 4),
            ("book", 8),
            ("backpack", 3),
            ("box", 3),
        ),
        (
            ("door", 0.5, 4.5),
            ("kitchenette", 11.0, 8.0),
            ("charging dock", 0.8, 0.8),
            ("meeting corner", 9.5, 1.5),
        ),
        seed=202,
    ),
    Recipe(
        "lab",
        "a robotics lab with workbenches",
        (10.0, 8.0, 3.0),
        (
            ("workbench", 5),
            ("stool", 6),
            ("chair", 3),
            ("microscope", 3),
            ("oscilloscope", 4),
            ("monitor", 3),
            ("laptop", 2),
            ("cabinet", 4),
            ("shelving unit", 2),
            ("box", 6),
            ("toolbox", 3),
            ("bottle", 6),
            ("fire extinguisher", 2),
            ("trash can", 2),
            ("helmet", 2),
            ("whiteboard", 1),
            ("fridge", 1),
            ("table", 1),
            ("counter", 1),
            ("kettle", 1),
            ("microwave", 1),
        ),
        (("door", 0.5, 4.0), ("charging dock", 9.3, 0.7), ("test area", 5.0, 6.5)),
        seed=303,
    ),
    Recipe(
        "warehouse",
        "a warehouse bay with racks and pallets",
        (20.0, 14.0, 5.0),
        (
            ("shelving unit", 8),
            ("pallet", 10),
            ("crate", 14),
            ("box", 30),
            ("barrel", 8),
            ("traffic cone", 8),
            ("ladder", 2),
            ("trash can", 3),
            ("fire extinguisher", 4),
            ("table", 2),
            ("chair", 3),
            ("laptop", 1),
            ("toolbox", 4),
            ("helmet", 3),
            ("workbench", 2),
            ("cabinet", 2),
        ),
        (
            ("loading dock", 19.0, 7.0),
            ("door", 0.6, 7.0),
            ("charging dock", 1.0, 1.0),
            ("office corner", 2.5, 12.0),
        ),
        seed=404,
    ),
)


def _r(x: float) -> float:
    return round(x, 3)


@dataclass
class _Placer:
    rng: random.Random
    width: float
    depth: float
    places: tuple[tuple[float, float], ...] = ()
    footprints: list[Rect] = field(default_factory=list)  # placed objects, and the places kept clear
    obstacles: list[Rect] = field(default_factory=list)  # placed objects only

    def free(self, x0: float, y0: float, x1: float, y1: float, margin: float) -> bool:
        if x0 < 0.1 or y0 < 0.1 or x1 > self.width - 0.1 or y1 > self.depth - 0.1:
            return False
        return all(
            x1 + margin <= a0 or x0 - margin >= a1 or y1 + margin <= b0 or y0 - margin >= b1
            for a0, b0, a1, b1 in self.footprints
        )

    def place(self, sx: float, sy: float, margin: float = 0.35) -> tuple[float, float, float] | None:
        for _ in range(400):
            yaw = self.rng.choice((0.0, math.pi / 2, 0.0, self.rng.uniform(-0.4, 0.4)))
            c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
            hx, hy = (c * sx + s * sy) / 2, (s * sx + c * sy) / 2
            x, y = self.rng.uniform(hx, self.width - hx), self.rng.uniform(hy, self.depth - hy)
            rect = (x - hx, y - hy, x + hx, y + hy)
            if self.free(*rect, margin) and walkable(
                [*self.obstacles, rect], self.width, self.depth, self.places
            ):
                self.footprints.append(rect)
                self.obstacles.append(rect)
                return x, y, yaw
        return None


def build_layout(recipe: Recipe) -> SceneLayout:
    """The ground truth: every object's class, full box, pose and colour."""
    rng = random.Random(recipe.seed)
    w, d, h = recipe.room
    placer = _Placer(rng, w, d, places=tuple((px, py) for _, px, py in recipe.places))
    for _, px, py in recipe.places:  # keep named places walkable
        placer.footprints.append((px - 0.45, py - 0.45, px + 0.45, py + 0.45))
    objects: list[LayoutObject] = []
    supports: list[LayoutObject] = []
    order = sorted(
        recipe.counts, key=lambda lc: {"support": 0, "floor": 1, "wall": 2, "small": 3}[CLASSES[lc[0]].role]
    )
    next_id = 1
    for label, count in order:
        spec = CLASSES[label]
        for _ in range(count):
            size = tuple(_r(rng.uniform(lo, hi)) for lo, hi in spec.size)
            if spec.primitive != "box":
                size = (size[0], size[0], size[0] if spec.primitive == "sphere" else size[2])
            sx, sy, sz = size
            color_name = rng.choice(spec.colors)
            center: tuple[float, float, float] | None = None
            yaw = 0.0
            if spec.role == "small":
                hosts = [
                    s for s in supports if s.label in spec.supports and s.size[0] > sx and s.size[1] > sy
                ]
                if hosts:
                    host = rng.choice(hosts)
                    levels = [host.size[2]] if host.label != "shelving unit" else [0.45, 1.15, 1.85]
                    top = rng.choice(levels)
                    hx, hy = (host.size[0] - sx) / 2, (host.size[1] - sy) / 2
                    lx, ly = rng.uniform(-hx, hx), rng.uniform(-hy, hy)
                    c, s = math.cos(host.yaw), math.sin(host.yaw)
                    cx, cy = host.center[0] + c * lx - s * ly, host.center[1] + s * lx + c * ly
                    center, yaw = (cx, cy, top + sz / 2), host.yaw
            if spec.role == "wall":
                along_x = rng.random() < 0.5
                if along_x:
                    center, yaw = (rng.uniform(sx, w - sx), d - sy / 2 - 0.01, spec.wall_z), 0.0
                else:
                    center, yaw = (w - sy / 2 - 0.01, rng.uniform(sx, d - sx), spec.wall_z), math.pi / 2
            if center is None:
                spot = placer.place(sx, sy, margin=0.3 if spec.role != "support" else 0.55)
                if spot is None:
                    raise RuntimeError(f"{recipe.name}: no room left for a {label}")
                center, yaw = (spot[0], spot[1], sz / 2), spot[2]
            obj = LayoutObject(
                id=next_id,
                label=label,
                center=(_r(center[0]), _r(center[1]), _r(center[2])),
                size=(sx, sy, sz),
                yaw=_r(yaw),
                color=COLORS[color_name],
                primitive=Primitive(spec.primitive),
                texture=rng.choice(("flat", "checker", "noise")),
                attributes={"color": color_name},
            )
            next_id += 1
            objects.append(obj)
            if spec.role == "support":
                supports.append(obj)
    return SceneLayout(
        name=recipe.name,
        description=recipe.description,
        room=AABB(min=(0.0, 0.0, 0.0), max=(w, d, h)),
        objects=tuple(objects),
        places=tuple(NamedPlace(name=n, point=(px, py, 0.0)) for n, px, py in recipe.places),
    )


# -- the online Scene Model --------------------------------------------------------------------
@dataclass
class _Track:
    """One online id over time."""

    oid: int
    gt_id: int | None
    label: str
    box: AABB  # the full box this track converges to
    appear: int
    final_coverage: float
    psnr: float | None
    conf: float
    candidates: tuple[tuple[str, float], ...]
    anchor: tuple[int, int, int]  # which side the partial box grows from, per axis (0 low / 1 high)
    absorbed_at: int | None = None  # merged into survivor at this version
    survivor: int | None = None
    removed_at: int | None = None
    relabel_at: int | None = None
    relabel_to: str | None = None
    split_at: int | None = None
    split_into: tuple[int, ...] = ()
    grows_into: AABB | None = None  # survivor: box after absorbing its fragment
    grows_at: int | None = None
    moved_from: AABB | None = None  # where the object stood before ``moved_at``
    moved_at: int | None = None
    survivor_track: _Track | None = None  # the track absorbing this one (ids are filled in later)
    split_tracks: tuple[_Track, _Track] | None = None  # the tracks this one splits into
    reused_by: _Track | None = None  # a new object that gets this (removed) track's id later


def _split_box(box: AABB, frac: float, first: bool) -> AABB:
    axis = 0 if box.size[0] >= box.size[1] else 1
    cut = box.min[axis] + frac * box.size[axis]
    lo, hi = list(box.min), list(box.max)
    if first:
        hi[axis] = cut
    else:
        lo[axis] = cut
    return AABB(min=(lo[0], lo[1], lo[2]), max=(hi[0], hi[1], hi[2]))


def _union(a: AABB, b: AABB) -> AABB:
    return AABB(
        min=(min(a.min[0], b.min[0]), min(a.min[1], b.min[1]), min(a.min[2], b.min[2])),
        max=(max(a.max[0], b.max[0]), max(a.max[1], b.max[1]), max(a.max[2], b.max[2])),
    )


def _partial(box: AABB, coverage: float, anchor: tuple[int, int, int], jitter: tuple[float, ...]) -> AABB:
    keep = 0.45 + 0.55 * coverage
    lo, hi = [], []
    for k in range(3):
        size = box.max[k] - box.min[k]
        part = size * (keep if k < 2 else min(1.0, keep + 0.2))
        if anchor[k] == 0:
            a, b = box.min[k], box.min[k] + part
        else:
            a, b = box.max[k] - part, box.max[k]
        lo.append(_r(a + jitter[k]))
        hi.append(_r(max(a + jitter[k], b + jitter[3 + k])))
    return AABB(min=(lo[0], lo[1], lo[2]), max=(hi[0], hi[1], hi[2]))


def _ghost_spot(
    rng: random.Random,
    solid: list[Rect],
    width: float,
    depth: float,
    size: float,
    places: tuple[tuple[float, float], ...],
) -> tuple[float, float]:
    """A ghost's centre: 0.2 m clear of every object, where it closes no passage (``walkable``), often
    against a wall in a crowded room."""
    h = size / 2
    for _ in range(1000):
        cx, cy = rng.uniform(h + 0.1, width - h - 0.1), rng.uniform(h + 0.1, depth - h - 0.1)
        rect = (cx - h, cy - h, cx + h, cy + h)
        clear = all(
            rect[2] + 0.2 <= a0 or rect[0] - 0.2 >= a1 or rect[3] + 0.2 <= b0 or rect[1] - 0.2 >= b1
            for a0, b0, a1, b1 in solid
        )
        if clear and walkable([*solid, rect], width, depth, places):
            solid.append(rect)
            return cx, cy
    raise RuntimeError("no open floor left for a ghost")


def _tracks(layout: SceneLayout, recipe: Recipe, rng: random.Random) -> list[_Track]:
    last = N_VERSIONS
    gt = list(layout.objects)
    tracks: list[_Track] = []

    def new_track(gt_id: int | None, label: str, box: AABB, appear: int) -> _Track:
        partial = rng.random() < 0.22
        poor = rng.random() < 0.18
        spec = CLASSES.get(label)
        conf = _r(rng.uniform(0.55, 0.97))
        cands: list[tuple[str, float]] = []
        if spec is not None and spec.confusions:
            other = rng.choice(spec.confusions)
            cands.append((other, _r(rng.uniform(0.05, max(0.06, 1.0 - conf - 0.02)))))
        return _Track(
            oid=0,
            gt_id=gt_id,
            label=label,
            box=box,
            appear=appear,
            final_coverage=_r(rng.uniform(0.15, 0.5) if partial else rng.uniform(0.6, 0.98)),
            psnr=_r(rng.uniform(11.0, 20.0) if poor else rng.uniform(23.0, 33.0)),
            conf=conf,
            candidates=tuple(cands),
            anchor=(rng.randint(0, 1), rng.randint(0, 1), 0),
        )

    rng.shuffle(gt)
    big = [o for o in gt if max(o.size) >= 0.4]
    fragmented = {o.id for o in big[: recipe.merges]}
    relabel_pool = [o for o in gt if o.id not in fragmented and CLASSES[o.label].confusions]
    relabeled = {o.id for o in relabel_pool[: recipe.relabels]}
    confused = {o.id for o in relabel_pool[recipe.relabels : recipe.relabels + recipe.confusions]}
    # one split per scene: two objects of the same class are first seen as one
    split_pair: tuple[LayoutObject, LayoutObject] | None = None
    by_label: dict[str, list[LayoutObject]] = {}
    for o in gt:
        if o.id not in fragmented and o.id not in relabeled and o.id not in confused:
            by_label.setdefault(o.label, []).append(o)
    best = math.inf
    for objs in by_label.values():
        for i, a in enumerate(objs):
            for b in objs[i + 1 :]:
                dist = math.dist(a.center, b.center)
                if dist < best:
                    best, split_pair = dist, (a, b)
    split_ids = {o.id for o in split_pair} if split_pair else set()
    for o in gt:
        if o.id in split_ids:
            continue
        appear = rng.choice((1, 1, 2, 2, 3, 4, 5, 6))
        if o.id in fragmented:
            appear = min(appear, 5)
            frac = rng.uniform(0.4, 0.6)
            ta = new_track(o.id, o.label, _split_box(o.aabb(), frac, True), appear)
            tb = new_track(o.id, o.label, _split_box(o.aabb(), frac, False), appear + rng.randint(0, 1))
            tb.candidates, tb.label = ta.candidates, ta.label
            at = rng.randint(max(ta.appear, tb.appear) + 2, last)
            tb.absorbed_at, ta.grows_into, ta.grows_at = at, o.aabb(), at
            tb.survivor = -1  # the track before it; filled in once ids are known
            tracks.extend((ta, tb))
            continue
        t = new_track(o.id, o.label, o.aabb(), appear)
        if o.id in relabeled:
            wrong = rng.choice(CLASSES[o.label].confusions)
            t.label, t.candidates = wrong, ((o.label, _r(rng.uniform(0.1, 0.35))),)
            t.appear = min(appear, 6)
            t.relabel_at, t.relabel_to = rng.randint(t.appear + 2, last), o.label
        if o.id in confused:
            t.label = rng.choice(CLASSES[o.label].confusions)
            t.candidates = ((o.label, _r(rng.uniform(0.15, max(0.16, 1.0 - t.conf - 0.02)))),)
        tracks.append(t)
    if split_pair is not None:
        a, b = split_pair
        src = new_track(None, a.label, _union(a.aabb(), b.aabb()), 1)
        src.split_at = rng.randint(4, last)
        ta, tb = (
            new_track(a.id, a.label, a.aabb(), src.split_at),
            new_track(b.id, b.label, b.aabb(), src.split_at),
        )
        tracks.extend((src, ta, tb))
        src.split_into = (-1, -1)
    labels = sorted({o.label for o in gt})
    solid = [(o.aabb().min[0], o.aabb().min[1], o.aabb().max[0], o.aabb().max[1]) for o in layout.objects]
    places = tuple((p.point[0], p.point[1]) for p in layout.places)
    for _ in range(recipe.ghosts):
        label = rng.choice(labels)
        sz = rng.uniform(0.2, 0.6)
        cx, cy = _ghost_spot(rng, solid, recipe.room[0], recipe.room[1], sz, places)
        box = AABB(
            min=(_r(cx - sz / 2), _r(cy - sz / 2), 0.0), max=(_r(cx + sz / 2), _r(cy + sz / 2), _r(sz))
        )
        g = new_track(None, label, box, rng.randint(1, 7))
        g.conf, g.final_coverage = _r(rng.uniform(0.3, 0.6)), _r(rng.uniform(0.05, 0.2))
        g.removed_at = rng.randint(g.appear + 2, last)
        tracks.append(g)
    taken = fragmented | relabeled | confused | split_ids
    _moves_and_undone_merges(tracks, taken, solid, places, recipe, new_track)
    # ids in order of first sight, as a mapper assigns them
    order = sorted(range(len(tracks)), key=lambda i: (tracks[i].appear, i))
    for n, i in enumerate(order, start=1):
        tracks[i].oid = n
    for i, t in enumerate(tracks):
        if t.survivor == -1:  # absorbed fragment: its survivor is the track before it
            t.survivor = tracks[i - 1].oid
        if t.split_into:
            t.split_into = (tracks[i + 1].oid, tracks[i + 2].oid)
        if t.survivor_track is not None:
            t.survivor = t.survivor_track.oid
        if t.split_tracks is not None:
            t.split_into = (t.split_tracks[0].oid, t.split_tracks[1].oid)
    _id_reuses(tracks, labels, solid, places, recipe)
    return tracks


def _id_reuses(
    tracks: list[_Track],
    labels: list[str],
    solid: list[Rect],
    places: tuple[tuple[float, float], ...],
    recipe: Recipe,
) -> None:
    """Id reuse after a removal: a removed ghost's id is given to a new, different object (another
    label, elsewhere, first seen at least 3 versions after the removal, so no removal episode acts on
    it). Its own random stream after every other draw, and the new track is kept out of ``tracks``
    (``reused_by``), so the rest of the scene is unchanged by it."""
    rng = random.Random(recipe.seed * 7919 + 29)
    last = N_VERSIONS
    ghosts = [t for t in tracks if t.gt_id is None and t.removed_at is not None and t.removed_at <= last - 3]
    for g in rng.sample(ghosts, min(len(ghosts), recipe.reuses)):
        assert g.removed_at is not None
        label = rng.choice([lb for lb in labels if lb != g.label])
        sz = rng.uniform(0.3, 0.6)
        cx, cy = _ghost_spot(rng, solid, recipe.room[0], recipe.room[1], sz, places)
        box = AABB(
            min=(_r(cx - sz / 2), _r(cy - sz / 2), 0.0), max=(_r(cx + sz / 2), _r(cy + sz / 2), _r(sz))
        )
        g.reused_by = _Track(
            oid=g.oid,
            gt_id=None,
            label=label,
            box=box,
            appear=rng.randint(g.removed_at + 3, last),
            final_coverage=_r(rng.uniform(0.6, 0.9)),
            psnr=_r(rng.uniform(23.0, 30.0)),
            conf=_r(rng.uniform(0.7, 0.95)),
            candidates=(),
            anchor=(rng.randint(0, 1), rng.randint(0, 1), 0),
        )


def _moves_and_undone_merges(
    tracks: list[_Track],
    taken: set[int],
    solid: list[Rect],
    places: tuple[tuple[float, float], ...],
    recipe: Recipe,
    new_track: Callable[[int | None, str, AABB, int], _Track],
) -> None:
    """Objects that move (seen first 1.5-2.5 m from where the layout has them, on free floor, then at
    their place from ``moved_at``) and merges undone: two different objects merged into one, split
    back into two new ids later. Their own random stream, after every other draw."""
    rng = random.Random(recipe.seed * 7919 + 17)
    last = N_VERSIONS
    w, d = recipe.room[0], recipe.room[1]
    plain = [
        t
        for t in tracks
        if t.gt_id is not None
        and t.gt_id not in taken
        and t.absorbed_at is None
        and t.grows_into is None
        and t.relabel_at is None
        and t.appear <= 6
    ]
    movable = [
        t
        for t in plain
        if CLASSES[t.label].role == "floor"
        and max(t.box.size[0], t.box.size[1]) <= 1.0
        and t.box.min[2] < 0.1
    ]
    moved: list[_Track] = []
    for t in rng.sample(movable, min(len(movable), 4 * recipe.moves)):
        if len(moved) == recipe.moves:
            break
        for _ in range(200):
            a, dist = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(1.5, 2.5)
            dx, dy = dist * math.cos(a), dist * math.sin(a)
            old = AABB(
                min=(_r(t.box.min[0] + dx), _r(t.box.min[1] + dy), t.box.min[2]),
                max=(_r(t.box.max[0] + dx), _r(t.box.max[1] + dy), t.box.max[2]),
            )
            rect = (old.min[0], old.min[1], old.max[0], old.max[1])
            inside = rect[0] > 0.2 and rect[1] > 0.2 and rect[2] < w - 0.2 and rect[3] < d - 0.2
            clear = inside and all(
                rect[2] + 0.2 <= a0 or rect[0] - 0.2 >= a1 or rect[3] + 0.2 <= b0 or rect[1] - 0.2 >= b1
                for a0, b0, a1, b1 in solid
            )
            if clear and walkable([*solid, rect], w, d, places):
                t.moved_from, t.moved_at = old, rng.randint(t.appear + 2, last - 1)
                moved.append(t)
                break
    rest = [t for t in plain if t not in moved]
    pairs = sorted(
        (
            (math.dist(x.box.center[:2], y.box.center[:2]), i, j)
            for i, x in enumerate(rest)
            for j, y in enumerate(rest)
            if i < j and x.label != y.label
        ),
    )
    used: set[int] = set()
    for _dist, i, j in pairs[: 8 * recipe.undone_merges]:
        if len(used) == 2 * recipe.undone_merges:
            break
        if i in used or j in used:
            continue
        x, y = rest[i], rest[j]
        at = rng.randint(max(x.appear, y.appear) + 1, last - 3)
        y.absorbed_at, y.survivor_track = at, x
        x.grows_into, x.grows_at = _union(x.box, y.box), at
        x.split_at = rng.randint(at + 2, last)
        assert x.gt_id is not None and y.gt_id is not None
        x2 = new_track(x.gt_id, x.label, x.box, x.split_at)
        y2 = new_track(y.gt_id, y.label, y.box, x.split_at)
        x.split_tracks = (x2, y2)
        tracks.extend((x2, y2))
        used |= {i, j}


def _state(t: _Track, version: int, rng: random.Random) -> SceneObject:
    progress = min(1.0, (version - t.appear + 1) / 5.0)
    coverage = _r(max(0.05, t.final_coverage * (0.5 + 0.5 * progress)))
    grown = t.grows_into is not None and t.grows_at is not None and version >= t.grows_at
    box = t.grows_into if (grown and t.grows_into is not None) else t.box
    if t.moved_from is not None and t.moved_at is not None and version < t.moved_at:
        box = t.moved_from
    jitter = tuple(rng.uniform(-0.02, 0.02) for _ in range(6))
    aabb = _partial(box, coverage, t.anchor, jitter)
    label, conf, cands = t.label, t.conf, t.candidates
    if t.relabel_at is not None and t.relabel_to is not None and version >= t.relabel_at:
        cands = ((t.label, _r(cands[0][1] if cands else 0.2)),)
        label, conf = t.relabel_to, _r(min(0.97, t.conf + 0.05))
    status = ObjectStatus.ACTIVE
    if t.absorbed_at is not None and version >= t.absorbed_at:
        status = ObjectStatus.ABSORBED
    if (t.removed_at is not None and version >= t.removed_at) or (
        t.split_at is not None and version >= t.split_at
    ):
        status = ObjectStatus.REMOVED
    views = 2 + 3 * (version - t.appear)
    psnr = t.psnr if t.psnr is None else _r(t.psnr - 3.0 * (1.0 - progress))
    return SceneObject(
        id=t.oid,
        label=label,
        label_confidence=conf,
        candidate_labels=tuple(LabelCandidate(label=lb, confidence=c) for lb, c in cands),
        centroid=aabb.center,
        aabb=aabb,
        coverage=coverage,
        quality=ObjectQuality(psnr_db=psnr, views=views, pixels=views * 900, last_observed=2.0 * version),
        first_seen=2.0 * t.appear,
        last_seen=2.0 * min(version, t.absorbed_at or version, t.removed_at or version),
        status=status,
    )


def _measured_colors(layout: SceneLayout, tracks: list[_Track], seed: int) -> dict[int, ColorAttribute]:
    """What a mapper measures as each track's dominant colour: 60 samples of the object's colour under
    shading (brightness x0.55..1.1), a little hue noise and 10% stray pixels of the floor or a wall, through
    ``scene_model.dominant_color``. Ghosts (no ground-truth object) see the floor. Its own random stream,
    so the rest of the scene is unchanged by it."""
    by_id = {o.id: o for o in layout.objects}
    out: dict[int, ColorAttribute] = {}
    for t in tracks:
        rng = random.Random(seed * 104729 + t.oid)
        base = by_id[t.gt_id].color if t.gt_id is not None and t.gt_id in by_id else layout.floor_color
        stray = (layout.floor_color, layout.wall_color)
        samples = []
        for _ in range(60):
            src = rng.choice(stray) if rng.random() < 0.1 else base
            k = rng.uniform(0.55, 1.1)
            lin = [min(1.0, max(0.0, c * k + rng.gauss(0.0, 0.02))) for c in src]
            samples.append(tuple(linear_to_srgb(c) for c in lin))
        col = dominant_color(samples)
        if col is not None:
            out[t.oid] = col
    return out


def build_online(layout: SceneLayout, recipe: Recipe) -> tuple[list[SceneModel], dict[int, int | None]]:
    """The Scene Model versions ``1..N_VERSIONS`` and the online-id -> ground-truth-id association."""
    rng = random.Random(recipe.seed * 7919 + 1)
    tracks = _tracks(layout, recipe, rng)
    by_oid = {t.oid: t for t in tracks}
    w, d, _h = recipe.room
    bounds = SceneBounds(aabb=layout.room, floor_z=0.0)
    colors = _measured_colors(layout, tracks, recipe.seed)
    waypoints = [(1.0, 1.0), (w - 1.0, 1.0), (w - 1.0, d - 1.0), (1.0, d - 1.0)]
    versions: list[SceneModel] = []
    merges: list[MergeEvent] = []
    splits: list[SplitEvent] = []
    for v in range(1, N_VERSIONS + 1):
        for t in tracks:
            if t.absorbed_at == v and t.survivor is not None:
                merges.append(
                    MergeEvent(
                        absorbed_id=t.oid,
                        survivor_id=t.survivor,
                        version=v,
                        evidence=_r(rng.uniform(0.7, 0.95)),
                    )
                )
            if t.split_at == v:
                splits.append(
                    SplitEvent(
                        source_id=t.oid,
                        result_ids=t.split_into,
                        version=v,
                        evidence=_r(rng.uniform(0.6, 0.9)),
                    )
                )
        objs = [_state(t, v, rng) for t in sorted(tracks, key=lambda t: t.oid) if t.appear <= v]
        # id reuse: from its first sight the new object takes the removed one's id (drawn from its own
        # stream, so every other object's draws are unchanged)
        objs = [
            _state(t.reused_by, v, random.Random(recipe.seed * 104729 + 31 * v + t.oid))
            if (t := by_oid[o.id]).reused_by is not None and v >= t.reused_by.appear
            else o
            for o in objs
        ]
        objs = list(
            with_attributes(
                SceneModel(version=1, timestamp=0.0, bounds=bounds, objects=tuple(objs)), colors
            ).objects
        )
        seg = (v - 1) / (N_VERSIONS - 1) * (len(waypoints) - 1)
        i = min(int(seg), len(waypoints) - 2)
        f = seg - i
        px = waypoints[i][0] + f * (waypoints[i + 1][0] - waypoints[i][0])
        py = waypoints[i][1] + f * (waypoints[i + 1][1] - waypoints[i][1])
        rects = [(o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1]) for o in objs]
        px, py = free_standing_point(rects, w, d, (px, py))
        versions.append(
            SceneModel(
                scene_id=recipe.name,
                version=v,
                timestamp=2.0 * v,
                bounds=bounds,
                gaussian_count=20_000 * v + 350 * len(objs),
                mapper=MapperStats(frames=60 * v, fps=30.0, pose_source="synthetic"),
                robot=RobotPose(
                    position=(_r(px), _r(py), 0.0),
                    yaw=_r(math.atan2(py - d / 2, px - w / 2) + math.pi),
                    timestamp=2.0 * v,
                ),
                objects=tuple(objs),
                merges=tuple(merges),
                splits=tuple(splits),
            )
        )
    return versions, {t.oid: t.gt_id for t in tracks}


def write_scenes(root: str | Path) -> list[Path]:
    """Generate the four scenes into ``root/<name>/`` (deterministic: same bytes every run)."""
    root = Path(root)
    out = []
    for recipe in RECIPES:
        layout = build_layout(recipe)
        versions, gt_of = build_online(layout, recipe)
        meta = SceneMeta(
            name=recipe.name,
            source="synthetic",
            generator=f"eval_corpus._scenegen seed={recipe.seed}",
            gt_of=gt_of,
        )
        write_scene(root / recipe.name, layout, versions, meta)
        out.append(root / recipe.name)
    return out
