"""Synthetic Scene Models: a seeded random room full of objects, and its next versions.

Used by ``cogreal scene generate``, the store benchmark and tests. Deterministic for a seed.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from ._models import (
    AABB,
    OBB,
    LabelCandidate,
    MapperStats,
    MergeEvent,
    ObjectQuality,
    ObjectStatus,
    RobotPose,
    SceneBounds,
    SceneModel,
    SceneObject,
    SplitEvent,
)

LABELS = (
    "chair",
    "table",
    "sofa",
    "lamp",
    "cup",
    "book",
    "plant",
    "monitor",
    "keyboard",
    "bottle",
    "cabinet",
    "bin",
    "backpack",
    "box",
    "door",
)
PERIOD_S = 2.0  # the mapper publishes every ~2 s


def make_object(
    object_id: int, rng: random.Random, timestamp: float, room: tuple[float, float] = (10.0, 8.0)
) -> SceneObject:
    """One random object on the floor of a ``room`` (x, y extent in metres)."""
    label = rng.choice(LABELS)
    other = rng.choice([lab for lab in LABELS if lab != label])
    conf = round(rng.uniform(0.5, 0.99), 3)
    sx, sy, sz = (round(rng.uniform(0.1, 1.2), 3) for _ in range(3))
    cx = round(rng.uniform(sx / 2, room[0] - sx / 2), 3)
    cy = round(rng.uniform(sy / 2, room[1] - sy / 2), 3)
    cz = round(sz / 2, 3)
    return SceneObject(
        id=object_id,
        label=label,
        label_confidence=conf,
        candidate_labels=(
            LabelCandidate(label=label, confidence=conf),
            LabelCandidate(label=other, confidence=round(1 - conf, 3)),
        ),
        centroid=(cx, cy, cz),
        aabb=AABB(min=(cx - sx / 2, cy - sy / 2, 0.0), max=(cx + sx / 2, cy + sy / 2, sz)),
        obb=OBB(center=(cx, cy, cz), extent=(sx, sy, sz)),
        coverage=round(rng.uniform(0.2, 1.0), 3),
        quality=ObjectQuality(
            psnr_db=round(rng.uniform(18.0, 34.0), 2),
            views=rng.randint(1, 40),
            pixels=rng.randint(500, 50_000),
            last_observed=timestamp,
        ),
        first_seen=timestamp,
        last_seen=timestamp,
    )


def make_snapshot(
    version: int = 1,
    n_objects: int = 20,
    *,
    seed: int = 0,
    scene_id: str = "default",
    first_id: int = 0,
) -> SceneModel:
    """A snapshot of a 10 m x 8 m room with ``n_objects`` random objects (ids from ``first_id``)."""
    rng = random.Random(seed)
    ts = version * PERIOD_S
    objs = tuple(make_object(first_id + i, rng, ts) for i in range(n_objects))
    return SceneModel(
        scene_id=scene_id,
        version=version,
        timestamp=ts,
        bounds=SceneBounds(aabb=AABB(min=(0.0, 0.0, 0.0), max=(10.0, 8.0, 3.0))),
        gaussian_count=2_000 * n_objects,
        mapper=MapperStats(frames=version * 60, fps=30.0, pose_source="synthetic"),
        robot=RobotPose(position=(1.0, 1.0, 0.0), yaw=0.0, timestamp=ts),
        objects=objs,
    )


def evolve_snapshot(
    prev: SceneModel,
    *,
    changed: int = 0,
    seed: int = 0,
    merges: Sequence[tuple[int, int]] = (),
    splits: Sequence[tuple[int, Sequence[int]]] = (),
    removed: Sequence[int] = (),
    added: int = 0,
    version: int | None = None,
) -> SceneModel:
    """The next version of ``prev``: ``changed`` active objects re-observed (moved a little,
    ``last_seen`` advanced), ``merges`` (absorbed, survivor) marked absorbed, ``splits``
    (source, new ids) with the new ids created next to the source (the source is removed unless it
    is listed among its results), ``removed`` ids marked removed, ``added`` new objects."""
    v = prev.version + 1 if version is None else version
    ts = v * PERIOD_S
    rng = random.Random(seed * 1_000_003 + v)
    objs = {o.id: o for o in prev.objects}
    active = sorted(o.id for o in prev.objects if o.status is ObjectStatus.ACTIVE)
    for oid in rng.sample(active, min(changed, len(active))):
        o = objs[oid]
        dx, dy = rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)
        c = (o.centroid[0] + dx, o.centroid[1] + dy, o.centroid[2])
        box = AABB(
            min=(o.aabb.min[0] + dx, o.aabb.min[1] + dy, o.aabb.min[2]),
            max=(o.aabb.max[0] + dx, o.aabb.max[1] + dy, o.aabb.max[2]),
        )
        q = o.quality.model_copy(update={"views": o.quality.views + 1, "last_observed": ts})
        obb = None if o.obb is None else o.obb.model_copy(update={"center": c})
        objs[oid] = o.model_copy(
            update={"centroid": c, "aabb": box, "obb": obb, "quality": q, "last_seen": ts}
        )
    next_id = max(objs, default=-1) + 1
    merge_events = list(prev.merges)
    for absorbed, survivor in merges:
        objs[absorbed] = objs[absorbed].model_copy(update={"status": ObjectStatus.ABSORBED})
        merge_events.append(MergeEvent(absorbed_id=absorbed, survivor_id=survivor, version=v, evidence=0.9))
    split_events = list(prev.splits)
    for source, results in splits:
        for r in results:
            if r not in objs:
                base = objs[source]
                objs[r] = base.model_copy(update={"id": r, "first_seen": ts, "last_seen": ts})
                next_id = max(next_id, r + 1)
        if source not in results:
            objs[source] = objs[source].model_copy(update={"status": ObjectStatus.REMOVED})
        split_events.append(SplitEvent(source_id=source, result_ids=tuple(results), version=v, evidence=0.8))
    for oid in removed:
        objs[oid] = objs[oid].model_copy(update={"status": ObjectStatus.REMOVED})
    for _ in range(added):
        objs[next_id] = make_object(next_id, rng, ts)
        next_id += 1
    return prev.model_copy(
        update={
            "version": v,
            "timestamp": ts,
            "objects": tuple(objs[k] for k in sorted(objs)),
            "merges": tuple(merge_events),
            "splits": tuple(split_events),
            "mapper": prev.mapper.model_copy(update={"frames": prev.mapper.frames + 60}),
        }
    )
