"""Canonical JSON of objects and snapshots, and the trusted fast decoder used by the store.

``object_json`` is the canonical form the store hashes to decide whether an object changed
(pydantic dumps fields in declaration order, so equal objects give equal bytes). Rows read back
from the store were validated when they were published, so ``decode_object`` rebuilds them with
``model_construct`` instead of re-running every validator; ``decode_object_validated`` is the slow
readable reference that tests compare it against.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from ._models import (
    AABB,
    OBB,
    LabelCandidate,
    MergeEvent,
    ObjectQuality,
    ObjectStatus,
    SceneModel,
    SceneObject,
    SplitEvent,
    Vec3,
)

HEADER_EXCLUDE = frozenset({"objects", "merges", "splits"})


def object_json(obj: SceneObject) -> str:
    """The canonical JSON of one object (compact, declaration order)."""
    return obj.model_dump_json()


def state_hash(state_json: str) -> str:
    """A 128-bit hex digest of a canonical JSON string."""
    return hashlib.blake2b(state_json.encode(), digest_size=16).hexdigest()


def header_json(snapshot: SceneModel) -> str:
    """The snapshot without its objects and lineage (stored once per version)."""
    return snapshot.model_dump_json(exclude=set(HEADER_EXCLUDE))


def _vec(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def decode_object(state_json: str) -> SceneObject:
    """Fast trusted decode of a stored object row (no validators run)."""
    d = json.loads(state_json)
    obb = d.get("obb")
    q = d["quality"]
    return SceneObject.model_construct(
        id=d["id"],
        label=d["label"],
        label_confidence=d["label_confidence"],
        candidate_labels=tuple(
            LabelCandidate.model_construct(label=c["label"], confidence=c["confidence"])
            for c in d["candidate_labels"]
        ),
        centroid=_vec(d["centroid"]),
        aabb=AABB.model_construct(min=_vec(d["aabb"]["min"]), max=_vec(d["aabb"]["max"])),
        obb=None
        if obb is None
        else OBB.model_construct(
            center=_vec(obb["center"]),
            extent=_vec(obb["extent"]),
            rotation=(_vec(obb["rotation"][0]), _vec(obb["rotation"][1]), _vec(obb["rotation"][2])),
        ),
        coverage=d["coverage"],
        quality=ObjectQuality.model_construct(
            psnr_db=q["psnr_db"], views=q["views"], pixels=q["pixels"], last_observed=q["last_observed"]
        ),
        first_seen=d["first_seen"],
        last_seen=d["last_seen"],
        status=ObjectStatus(d["status"]),
    )


def decode_object_validated(state_json: str) -> SceneObject:
    """The slow reference decoder: full pydantic validation."""
    return SceneObject.model_validate_json(state_json)


def assemble_snapshot(
    header: str,
    objects: tuple[SceneObject, ...],
    merges: tuple[MergeEvent, ...],
    splits: tuple[SplitEvent, ...],
) -> SceneModel:
    """Rebuild a snapshot from its stored header and parts (header validated, parts trusted)."""
    base = SceneModel.model_validate_json(header)
    return base.model_copy(update={"objects": objects, "merges": merges, "splits": splits})


def canonical_snapshot(snapshot: SceneModel) -> SceneModel:
    """The form the store returns: objects sorted by id, lineage in (version, given order)."""
    objs = tuple(sorted(snapshot.objects, key=lambda o: o.id))
    merges = tuple(sorted(snapshot.merges, key=lambda m: m.version))
    splits = tuple(sorted(snapshot.splits, key=lambda s: s.version))
    return snapshot.model_copy(update={"objects": objs, "merges": merges, "splits": splits})
