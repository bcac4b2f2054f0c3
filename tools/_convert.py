"""Scene Model / store objects -> the tools' wire models (separate classes per use)."""

from __future__ import annotations

import math

from scene_model import AABB, MemoryRecord, SceneObject

from ._results import LabelScore, MemoryItem, ObjectDetail
from ._types import BoxOut, ObjectBrief


def box_out(b: AABB) -> BoxOut:
    return BoxOut(min=list(b.min), max=list(b.max))


def brief(o: SceneObject, distance_m: float | None = None) -> ObjectBrief:
    return ObjectBrief(
        id=o.id,
        label=o.label,
        label_confidence=o.label_confidence,
        centroid=list(o.centroid),
        aabb=box_out(o.aabb),
        coverage=o.coverage,
        psnr_db=o.quality.psnr_db,
        distance_m=None if distance_m is None else round(distance_m, 4),
    )


def detail(o: SceneObject) -> ObjectDetail:
    yaw = None
    if o.obb is not None:
        r = o.obb.rotation
        yaw = math.atan2(r[1][0], r[0][0])
    return ObjectDetail(
        id=o.id,
        label=o.label,
        label_confidence=o.label_confidence,
        candidate_labels=[LabelScore(label=c.label, confidence=c.confidence) for c in o.candidate_labels],
        status=o.status.value,
        centroid=list(o.centroid),
        aabb=box_out(o.aabb),
        size=list(o.obb.extent if o.obb is not None else o.aabb.size),
        yaw=yaw,
        coverage=o.coverage,
        psnr_db=o.quality.psnr_db,
        views=o.quality.views,
        first_seen=o.first_seen,
        last_seen=o.last_seen,
    )


def memory_item(r: MemoryRecord) -> MemoryItem:
    return MemoryItem(
        id=r.id,
        kind=r.kind.value,  # type: ignore[arg-type]
        text=r.text,
        object_id=r.object_id,
        point=list(r.point) if r.point is not None else None,
        place=r.name,
        scene_version=r.scene_version,
        created_at=r.created_at,
    )
