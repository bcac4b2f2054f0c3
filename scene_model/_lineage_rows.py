"""Loading a scene's lineage (merges, splits, first appearances) from its rows, incrementally."""

from __future__ import annotations

import json

from sqlalchemy import Connection, select

from ._lineage import LineageIndex
from ._models import MergeEvent, SplitEvent
from ._tables import MergeRow, ObjectIdentityRow, SplitRow, table_of

MR = table_of(MergeRow).c
SR = table_of(SplitRow).c
ID = table_of(ObjectIdentityRow).c


def load_lineage(conn: Connection, scene_id: str, index: LineageIndex, after: int, upto: int) -> None:
    """Add to ``index`` every event and identity of ``scene_id`` with ``after < version <= upto``,
    in version order (rows were validated when they were published: no re-validation here)."""
    for row in conn.execute(
        select(MR.absorbed_id, MR.survivor_id, MR.version, MR.evidence)
        .where(MR.scene_id == scene_id, MR.version > after, MR.version <= upto)
        .order_by(MR.version, MR.id)
    ):
        index.add_merge(
            MergeEvent.model_construct(
                absorbed_id=int(row[0]), survivor_id=int(row[1]), version=int(row[2]), evidence=row[3]
            )
        )
    for row in conn.execute(
        select(SR.source_id, SR.result_ids_json, SR.version, SR.evidence)
        .where(SR.scene_id == scene_id, SR.version > after, SR.version <= upto)
        .order_by(SR.version, SR.id)
    ):
        index.add_split(
            SplitEvent.model_construct(
                source_id=int(row[0]),
                result_ids=tuple(int(r) for r in json.loads(row[1])),
                version=int(row[2]),
                evidence=row[3],
            )
        )
    for oid, fv in conn.execute(
        select(ID.object_id, ID.first_version).where(
            ID.scene_id == scene_id, ID.first_version > after, ID.first_version <= upto
        )
    ):
        index.add_identity(int(oid), int(fv))
