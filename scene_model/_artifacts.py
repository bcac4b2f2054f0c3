"""The map's heavy artefacts (the TSDF mesh, the Gaussians) stored with the version they belong to.

Blobs in the store rather than files beside it: every ``cogreal serve`` on the same store URL (a second
host on PostgreSQL included) serves them without a shared file system, they are written in one
transaction with a content hash (a reader never sees half a file), and retention is one ``DELETE``.
Only the newest ``keep`` artefacts of each kind are kept (a mesh every few seconds would otherwise grow
the store by megabytes a minute); the Scene Model rows keep their own, longer history.
"""

from __future__ import annotations

import hashlib
import time

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import Connection, delete, insert, select

from ._errors import SnapshotValidationError
from ._tables import ArtifactRow, table_of

A = table_of(ArtifactRow).c
ARTIFACT_KINDS = ("mesh", "gaussians", "splats", "splat_delta")  # layouts of the last two: _splats.py
MAX_ARTIFACT_BYTES = 256 * 1024 * 1024


class ArtifactInfo(BaseModel):
    model_config = ConfigDict(frozen=True)

    scene_id: str
    kind: str
    version: int = Field(ge=1)
    sha256: str
    content_type: str
    n_bytes: int = Field(ge=0)
    created_at: float


class Artifact(ArtifactInfo):
    data: bytes


def check_artifact(kind: str, data: bytes, content_type: str) -> None:
    if kind not in ARTIFACT_KINDS:
        raise SnapshotValidationError(
            f"unknown artefact kind {kind!r} (known: {ARTIFACT_KINDS})", field="kind"
        )
    if not data:
        raise SnapshotValidationError("an artefact cannot be empty", field="data")
    if len(data) > MAX_ARTIFACT_BYTES:
        raise SnapshotValidationError(
            f"artefact of {len(data)} bytes exceeds {MAX_ARTIFACT_BYTES}", field="data"
        )
    if not content_type or len(content_type) > 100:
        raise SnapshotValidationError("content_type must be 1-100 characters", field="content_type")


def write_artifact(
    conn: Connection, scene_id: str, version: int, kind: str, data: bytes, content_type: str, keep: int
) -> ArtifactInfo:
    sha = hashlib.sha256(data).hexdigest()
    now = time.time()
    conn.execute(delete(ArtifactRow).where(A.scene_id == scene_id, A.kind == kind, A.version == version))
    conn.execute(
        insert(ArtifactRow).values(
            scene_id=scene_id,
            kind=kind,
            version=version,
            sha256=sha,
            content_type=content_type,
            n_bytes=len(data),
            data=data,
            created_at=now,
        )
    )
    kept = [
        int(r[0])
        for r in conn.execute(
            select(A.version)
            .where(A.scene_id == scene_id, A.kind == kind)
            .order_by(A.version.desc())
            .limit(max(1, keep))
        )
    ]
    conn.execute(delete(ArtifactRow).where(A.scene_id == scene_id, A.kind == kind, A.version < kept[-1]))
    return ArtifactInfo(
        scene_id=scene_id,
        kind=kind,
        version=version,
        sha256=sha,
        content_type=content_type,
        n_bytes=len(data),
        created_at=now,
    )


_INFO_COLS = (A.scene_id, A.kind, A.version, A.sha256, A.content_type, A.n_bytes, A.created_at)


def read_artifact(
    conn: Connection, scene_id: str, kind: str, version: int | None, *, with_data: bool
) -> Artifact | ArtifactInfo | None:
    """The newest artefact of ``kind`` at or before ``version`` (None: the newest of all)."""
    cols = (*_INFO_COLS, A.data) if with_data else _INFO_COLS
    q = select(*cols).where(A.scene_id == scene_id, A.kind == kind)
    if version is not None:
        q = q.where(A.version <= version)
    row = conn.execute(q.order_by(A.version.desc()).limit(1)).first()
    if row is None:
        return None
    m = row._mapping
    info = {
        k: m[k] for k in ("scene_id", "kind", "version", "sha256", "content_type", "n_bytes", "created_at")
    }
    return Artifact(**info, data=bytes(m["data"])) if with_data else ArtifactInfo(**info)
