"""Storage rows of the Scene Model store (SQLModel tables) and the layout history.

These classes are the database layout only; the wire format is ``_models.py``. Object states are
rows valid over a version range ``[valid_from, valid_to)``; a row that is still current has
``valid_to = OPEN_END`` (a sentinel rather than NULL so one range predicate serves every version).

Layout versions (``schema_meta.store_schema_version``):

1. ``scene_version``, ``object_state`` (without ``state_hash``), ``merge_event``, ``split_event``,
   ``memory_record``.
2. adds ``object_identity`` (first version of every id, kept by compaction) and
   ``object_state.state_hash``.
3. adds the index ``ix_object_state_from (scene_id, valid_from)`` (incremental reads of what
   changed between two versions).
4. adds ``scene_artifact``: the map's heavy artefacts of a version (TSDF mesh, Gaussians PLY) as blobs,
   so that every server on the same store serves them (no shared file system needed).
5. adds the agent's state (``_agent_tables.py``): ``agent_proposal``, ``dispatch_outbox``,
   ``agent_mission``, ``agent_session``.
6. adds ``agent_event``: the durable event log (global sequence, ``Last-Event-ID`` across workers and
   restarts).

``_migrate.ensure_schema`` upgrades an older database in place, one step at a time.
"""

from __future__ import annotations

from typing import cast

from sqlalchemy import (
    BigInteger,
    Column,
    ForeignKeyConstraint,
    Index,
    LargeBinary,
    Table,
    Text,
    UniqueConstraint,
)
from sqlmodel import Field, SQLModel

from ._agent_tables import AGENT_MODELS, AGENT_MODELS_V5, EventRow

STORE_SCHEMA_VERSION = 6
OPEN_END = 2**62  # valid_to of an object state that is still current


class SchemaMetaRow(SQLModel, table=True):
    __tablename__ = "schema_meta"

    key: str = Field(primary_key=True, max_length=64)
    value: str = Field(max_length=200)


class VersionRow(SQLModel, table=True):
    """One published version. Written last in the publish transaction."""

    __tablename__ = "scene_version"

    scene_id: str = Field(primary_key=True, max_length=200)
    version: int = Field(sa_column_kwargs={"primary_key": True}, sa_type=BigInteger)
    timestamp: float
    header_json: str = Field(sa_column=Column(Text, nullable=False))
    n_objects: int
    n_written: int = Field(description="object rows written by this version")
    created_at: float


class ObjectIdentityRow(SQLModel, table=True):
    """Every id a scene has ever had, with the version it first appeared in (never compacted)."""

    __tablename__ = "object_identity"

    scene_id: str = Field(primary_key=True, max_length=200)
    object_id: int = Field(sa_column_kwargs={"primary_key": True}, sa_type=BigInteger)
    first_version: int = Field(sa_type=BigInteger)


class ObjectStateRow(SQLModel, table=True):
    """An object's state, valid for versions ``valid_from <= v < valid_to``."""

    __tablename__ = "object_state"
    __table_args__ = (
        Index("ix_object_state_range", "scene_id", "valid_to", "valid_from"),
        Index("ix_object_state_object", "scene_id", "object_id", "valid_from"),
        Index("ix_object_state_from", "scene_id", "valid_from"),
        ForeignKeyConstraint(
            ["scene_id", "object_id"], ["object_identity.scene_id", "object_identity.object_id"]
        ),
    )

    id: int | None = Field(default=None, primary_key=True)
    scene_id: str = Field(max_length=200)
    object_id: int = Field(sa_type=BigInteger)
    valid_from: int = Field(sa_type=BigInteger)
    valid_to: int = Field(default=OPEN_END, sa_type=BigInteger)
    state_hash: str = Field(max_length=32)
    state_json: str = Field(sa_column=Column(Text, nullable=False))


class MergeRow(SQLModel, table=True):
    __tablename__ = "merge_event"
    __table_args__ = (
        UniqueConstraint("scene_id", "absorbed_id", name="uq_merge_absorbed"),
        Index("ix_merge_version", "scene_id", "version"),
        ForeignKeyConstraint(
            ["scene_id", "absorbed_id"], ["object_identity.scene_id", "object_identity.object_id"]
        ),
        ForeignKeyConstraint(
            ["scene_id", "survivor_id"], ["object_identity.scene_id", "object_identity.object_id"]
        ),
    )

    id: int | None = Field(default=None, primary_key=True)
    scene_id: str = Field(max_length=200)
    absorbed_id: int = Field(sa_type=BigInteger)
    survivor_id: int = Field(sa_type=BigInteger)
    version: int = Field(sa_type=BigInteger)
    evidence: float


class SplitRow(SQLModel, table=True):
    __tablename__ = "split_event"
    __table_args__ = (
        Index("ix_split_version", "scene_id", "version"),
        ForeignKeyConstraint(
            ["scene_id", "source_id"], ["object_identity.scene_id", "object_identity.object_id"]
        ),
    )

    id: int | None = Field(default=None, primary_key=True)
    scene_id: str = Field(max_length=200)
    source_id: int = Field(sa_type=BigInteger)
    result_ids_json: str = Field(max_length=100_000)
    version: int = Field(sa_type=BigInteger)
    evidence: float


class MemoryRow(SQLModel, table=True):
    __tablename__ = "memory_record"
    __table_args__ = (Index("ix_memory_session", "session_id"),)

    id: int | None = Field(default=None, primary_key=True)
    session_id: str = Field(max_length=200)
    kind: str = Field(max_length=16)
    text: str = Field(sa_column=Column(Text, nullable=False))
    object_id: int | None = Field(default=None, sa_type=BigInteger)
    point_json: str | None = Field(default=None, max_length=200)
    name: str | None = Field(default=None, max_length=200)
    scene_version: int = Field(sa_type=BigInteger)
    created_at: float


class ArtifactRow(SQLModel, table=True):
    """One heavy artefact of a published version (``kind``: ``mesh`` or ``gaussians``), content-hashed."""

    __tablename__ = "scene_artifact"

    scene_id: str = Field(primary_key=True, max_length=200)
    kind: str = Field(primary_key=True, max_length=32)
    version: int = Field(sa_column_kwargs={"primary_key": True}, sa_type=BigInteger)
    sha256: str = Field(max_length=64)
    content_type: str = Field(max_length=100)
    n_bytes: int = Field(sa_type=BigInteger)
    data: bytes = Field(sa_column=Column(LargeBinary, nullable=False))
    created_at: float


def table_of(model: type[SQLModel]) -> Table:
    """The SQLAlchemy ``Table`` behind a SQLModel table class."""
    return cast(Table, model.__table__)  # type: ignore[attr-defined]


TABLES = [
    table_of(m)
    for m in (
        SchemaMetaRow,
        VersionRow,
        ObjectIdentityRow,
        ObjectStateRow,
        MergeRow,
        SplitRow,
        MemoryRow,
        ArtifactRow,
        *AGENT_MODELS,
    )
]
AGENT_TABLES = [table_of(m) for m in AGENT_MODELS]
AGENT_TABLES_V5 = [table_of(m) for m in AGENT_MODELS_V5]
EVENT_TABLE = table_of(EventRow)

# Layout 1, kept verbatim so tests can build a database "written by an older release".
LAYOUT_V1_DDL = (
    "CREATE TABLE schema_meta (key VARCHAR(64) PRIMARY KEY, value VARCHAR(200) NOT NULL)",
    "CREATE TABLE scene_version (scene_id VARCHAR(200) NOT NULL, version BIGINT NOT NULL, "
    "timestamp FLOAT NOT NULL, header_json TEXT NOT NULL, n_objects INTEGER NOT NULL, "
    "n_written INTEGER NOT NULL, created_at FLOAT NOT NULL, PRIMARY KEY (scene_id, version))",
    "CREATE TABLE object_state (id INTEGER PRIMARY KEY, scene_id VARCHAR(200) NOT NULL, "
    "object_id BIGINT NOT NULL, valid_from BIGINT NOT NULL, valid_to BIGINT NOT NULL, "
    "state_json TEXT NOT NULL)",
    "CREATE INDEX ix_object_state_range ON object_state (scene_id, valid_to, valid_from)",
    "CREATE INDEX ix_object_state_object ON object_state (scene_id, object_id, valid_from)",
    "CREATE TABLE merge_event (id INTEGER PRIMARY KEY, scene_id VARCHAR(200) NOT NULL, "
    "absorbed_id BIGINT NOT NULL, survivor_id BIGINT NOT NULL, version BIGINT NOT NULL, "
    "evidence FLOAT NOT NULL, CONSTRAINT uq_merge_absorbed UNIQUE (scene_id, absorbed_id))",
    "CREATE INDEX ix_merge_version ON merge_event (scene_id, version)",
    "CREATE TABLE split_event (id INTEGER PRIMARY KEY, scene_id VARCHAR(200) NOT NULL, "
    "source_id BIGINT NOT NULL, result_ids_json VARCHAR(100000) NOT NULL, version BIGINT NOT NULL, "
    "evidence FLOAT NOT NULL)",
    "CREATE INDEX ix_split_version ON split_event (scene_id, version)",
    "CREATE TABLE memory_record (id INTEGER PRIMARY KEY, session_id VARCHAR(200) NOT NULL, "
    "kind VARCHAR(16) NOT NULL, text TEXT NOT NULL, object_id BIGINT, point_json VARCHAR(200), "
    "name VARCHAR(200), scene_version BIGINT NOT NULL, created_at FLOAT NOT NULL)",
    "CREATE INDEX ix_memory_session ON memory_record (session_id)",
    "INSERT INTO schema_meta (key, value) VALUES ('store_schema_version', '1')",
)
