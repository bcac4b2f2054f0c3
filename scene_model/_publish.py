"""Writing one version: which rows a snapshot opens and closes, and the statements that store them.

``plan_version`` compares the snapshot with the open rows (one hash per object) and returns what
changes; ``write_version`` writes it inside the caller's transaction: identities of new objects, the
closed rows (``valid_to = v``), the new rows, lineage, and the ``scene_version`` row last. Readers
only read versions that have that row, so a failure anywhere before it leaves nothing visible.
"""

from __future__ import annotations

import json
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, insert, update

from ._codec import header_json, object_json, state_hash
from ._errors import SnapshotValidationError
from ._models import MergeEvent, SceneModel, SceneObject, SplitEvent
from ._tables import (
    OPEN_END,
    MergeRow,
    ObjectIdentityRow,
    ObjectStateRow,
    SplitRow,
    VersionRow,
    table_of,
)

_CHUNK = 500  # ids per IN (...) list

OS = table_of(ObjectStateRow).c


@dataclass
class OpenState:
    """What the open rows of a scene hold at ``version``: object id -> hash, and the objects
    this process published then (empty when the hashes were loaded from the database)."""

    version: int
    hashes: dict[int, str]
    objects: tuple[SceneObject, ...]


@dataclass(frozen=True)
class VersionPlan:
    """The rows one publish writes, and the open hashes once it has committed."""

    scene_id: str
    version: int
    rows: list[dict[str, Any]]  # new object_state rows
    to_close: list[int]  # object ids whose open row ends at ``version``
    new_ids: list[int]  # object ids never seen before in this scene, ascending
    merges: Sequence[MergeEvent]
    splits: Sequence[SplitEvent]
    hashes: dict[int, str]  # object id -> hash of its open row after this version


def objects_by_id(snap: SceneModel) -> dict[int, SceneObject]:
    """The snapshot's objects by id; ``SnapshotValidationError`` naming the first repeated id
    (also guards snapshots built with ``model_construct``, which skip validation)."""
    objs = snap.objects
    by_id = {o.id: o for o in objs}
    if len(by_id) != len(objs):
        seen: set[int] = set()
        for i, obj in enumerate(objs):
            if obj.id in seen:
                raise SnapshotValidationError(f"duplicate object id {obj.id}", field=f"objects[{i}].id")
            seen.add(obj.id)
    return by_id


def plan_version(
    snap: SceneModel,
    by_id: dict[int, SceneObject],
    prev: OpenState,
    known_ids: Collection[int],
    merges: Sequence[MergeEvent],
    splits: Sequence[SplitEvent],
) -> VersionPlan:
    """Rows for the objects whose canonical JSON hash differs from their open row's, the open rows
    to close (changed or vanished objects) and the ids not in ``known_ids`` (first appearances).

    Objects are immutable: the same instance at the same position as in this process's previous
    publish (``prev.objects``) has the hash recorded then, so only other objects are dumped and
    hashed (a reordered snapshot is still correct, just slower: its hashes decide)."""
    sid, v = snap.scene_id, snap.version
    objs = snap.objects
    fresh = [o for o, p in zip(objs, prev.objects, strict=False) if o is not p]
    fresh += objs[len(prev.objects) :]
    hashes = dict(prev.hashes)
    vanished = prev.hashes.keys() - by_id.keys()
    for oid in vanished:
        del hashes[oid]
    rows: list[dict[str, Any]] = []
    for obj in fresh:
        js = object_json(obj)
        h = state_hash(js)
        if hashes.get(obj.id) != h:
            hashes[obj.id] = h
            rows.append(
                {
                    "scene_id": sid,
                    "object_id": obj.id,
                    "valid_from": v,
                    "valid_to": OPEN_END,
                    "state_hash": h,
                    "state_json": js,
                }
            )
    to_close = [r["object_id"] for r in rows if r["object_id"] in prev.hashes]
    to_close += vanished
    new_ids = sorted(by_id.keys() - known_ids)
    return VersionPlan(sid, v, rows, to_close, new_ids, merges, splits, hashes)


def write_version(conn: Connection, snap: SceneModel, plan: VersionPlan) -> None:
    """Write ``plan`` in ``conn``'s transaction; the ``scene_version`` row is the last statement."""
    sid, v = plan.scene_id, plan.version
    if plan.new_ids:
        conn.execute(
            insert(ObjectIdentityRow),
            [{"scene_id": sid, "object_id": oid, "first_version": v} for oid in plan.new_ids],
        )
    for k in range(0, len(plan.to_close), _CHUNK):
        conn.execute(
            update(ObjectStateRow)
            .where(
                OS.scene_id == sid,
                OS.object_id.in_(plan.to_close[k : k + _CHUNK]),
                OS.valid_to == OPEN_END,
            )
            .values(valid_to=v)
        )
    if plan.rows:
        conn.execute(insert(ObjectStateRow), plan.rows)
    if plan.merges:
        conn.execute(
            insert(MergeRow),
            [
                {
                    "scene_id": sid,
                    "absorbed_id": m.absorbed_id,
                    "survivor_id": m.survivor_id,
                    "version": m.version,
                    "evidence": m.evidence,
                }
                for m in plan.merges
            ],
        )
    if plan.splits:
        conn.execute(
            insert(SplitRow),
            [
                {
                    "scene_id": sid,
                    "source_id": s.source_id,
                    "result_ids_json": json.dumps(list(s.result_ids)),
                    "version": s.version,
                    "evidence": s.evidence,
                }
                for s in plan.splits
            ],
        )
    conn.execute(
        insert(VersionRow),
        [
            {
                "scene_id": sid,
                "version": v,
                "timestamp": snap.timestamp,
                "header_json": header_json(snap),
                "n_objects": len(snap.objects),
                "n_written": len(plan.rows),
                "created_at": time.time(),
            }
        ],
    )
