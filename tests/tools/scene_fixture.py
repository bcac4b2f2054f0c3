"""A small, hand-made room whose spatial facts are known (used by tests/tools and tests/server).

Room 8 m x 6 m. Robot at (6, 1) facing +y. Version 1 has ten objects; version 2 merges chair 9
into chair 3 and removes plant 10.
"""

from __future__ import annotations

import math

from scene_model import (
    AABB,
    OBB,
    LabelCandidate,
    MergeEvent,
    ObjectQuality,
    ObjectStatus,
    RobotPose,
    SceneBounds,
    SceneModel,
    SceneObject,
    SceneStoreAPI,
)
from tools import SearchConfig, ToolConfig

OBJECTS = [
    # id, label, center, size, psnr, coverage
    (1, "table", (4.0, 3.0, 0.375), (1.6, 0.9, 0.75), 28.0, 0.9),
    (2, "cup", (4.2, 3.1, 0.80), (0.1, 0.1, 0.1), 24.0, 0.6),
    (3, "chair", (4.0, 1.9, 0.45), (0.5, 0.5, 0.9), 26.0, 0.8),
    (4, "chair", (4.0, 4.1, 0.45), (0.5, 0.5, 0.9), 25.0, 0.7),
    (5, "sofa", (1.2, 3.0, 0.4), (0.9, 2.0, 0.8), 30.0, 0.95),
    (6, "door", (7.95, 1.0, 1.0), (0.1, 0.9, 2.0), 27.0, 0.85),
    (7, "box", (3.6, 2.9, 0.15), (0.3, 0.3, 0.3), 21.0, 0.4),
    (8, "lamp", (7.0, 5.5, 0.8), (0.3, 0.3, 1.6), 15.0, 0.2),
    (9, "chair", (4.05, 1.85, 0.45), (0.5, 0.5, 0.9), 20.0, 0.3),
    (10, "plant", (0.5, 0.5, 0.4), (0.4, 0.4, 0.8), 23.0, 0.5),
]
ROBOT_START = (6.0, 1.0, math.pi / 2)
FAST = ToolConfig(search=SearchConfig(embeddings=False))  # no embedding model: fast tests


def _obj(oid: int, label: str, c: tuple[float, float, float], s: tuple[float, float, float], psnr: float, cov: float,
         status: ObjectStatus = ObjectStatus.ACTIVE) -> SceneObject:  # fmt: skip
    lo = (c[0] - s[0] / 2, c[1] - s[1] / 2, c[2] - s[2] / 2)
    hi = (c[0] + s[0] / 2, c[1] + s[1] / 2, c[2] + s[2] / 2)
    cands = (LabelCandidate(label=label, confidence=0.9),)
    if label == "sofa":
        cands += (LabelCandidate(label="bed", confidence=0.1),)
    return SceneObject(
        id=oid,
        label=label,
        label_confidence=0.9,
        candidate_labels=cands,
        centroid=c,
        aabb=AABB(min=lo, max=hi),
        obb=OBB(center=c, extent=s),
        coverage=cov,
        quality=ObjectQuality(psnr_db=psnr, views=10, pixels=1000, last_observed=1.0),
        first_seen=1.0,
        last_seen=2.0,
        status=status,
    )


def scene(version: int) -> SceneModel:
    objs = []
    for oid, label, c, s, p, cov in OBJECTS:
        status = ObjectStatus.ACTIVE
        if version >= 2 and oid == 9:
            status = ObjectStatus.ABSORBED
        if version >= 2 and oid == 10:
            status = ObjectStatus.REMOVED
        objs.append(_obj(oid, label, c, s, p, cov, status))
    merges = (MergeEvent(absorbed_id=9, survivor_id=3, version=2, evidence=0.9),) if version >= 2 else ()
    return SceneModel(
        version=version,
        timestamp=2.0 * version,
        bounds=SceneBounds(aabb=AABB(min=(0.0, 0.0, 0.0), max=(8.0, 6.0, 3.0))),
        robot=RobotPose(position=(ROBOT_START[0], ROBOT_START[1], 0.0), yaw=ROBOT_START[2], timestamp=1.0),
        objects=tuple(objs),
        merges=merges,
    )


def publish(store: SceneStoreAPI, upto: int = 2) -> None:
    for v in range(1, upto + 1):
        store.publish(scene(v))
