"""The Scene Model: typed, versioned map state, its SQL store and merge lineage."""

from ._agent_records import MissionRecord, MissionWrite, OutboxRecord, ProposalRecord, SessionRecord
from ._agent_store import AgentStateStore
from ._annotate import with_attributes
from ._api import SceneStoreAPI
from ._artifacts import ARTIFACT_KINDS, Artifact, ArtifactInfo
from ._attributes import (
    COLOR_NAMES,
    COLOR_TABLE,
    ColorAttribute,
    ObjectAttributes,
    SizeAttribute,
    SupportAttribute,
    dominant_color,
    named_color,
    srgb_to_lab,
)
from ._codec import canonical_snapshot, parse_snapshot
from ._dispatch_lease import DispatchLease
from ._errors import (
    LineageError,
    SceneModelError,
    SnapshotValidationError,
    StoreRuntimeError,
    StoreUnavailableError,
    UnknownObjectError,
    UnknownVersionError,
    VersionConflictError,
    WriterConflictError,
)
from ._event_log import EventDraft, EventListener, EventLog, EventRecord
from ._layout import LAYOUT_SCHEMA_VERSION, LayoutObject, NamedPlace, Primitive, SceneLayout
from ._memory import MemoryKind, MemoryRecord, MemoryRecordIn
from ._models import (
    AABB,
    OBB,
    SCHEMA_VERSION,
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
    Vec3,
    ViewScore,
    migrate_document,
)
from ._resolve import Resolution, ResolveMode, ResolveStatus
from ._schema import scene_model_json_schema
from ._splats import DELTA_TYPE, SPLATS_TYPE, DeltaHeader, SplatsHeader, record_bytes
from ._store import DEFAULT_URL, SceneStore, open_store
from ._synthetic import evolve_snapshot, make_snapshot
from ._tables import STORE_SCHEMA_VERSION
from ._watch import PublishWatcher, unwatch_publishes, watch_publishes

__all__ = [
    "AABB",
    "ARTIFACT_KINDS",
    "COLOR_NAMES",
    "COLOR_TABLE",
    "DEFAULT_URL",
    "DELTA_TYPE",
    "LAYOUT_SCHEMA_VERSION",
    "OBB",
    "SCHEMA_VERSION",
    "SPLATS_TYPE",
    "STORE_SCHEMA_VERSION",
    "AgentStateStore",
    "Artifact",
    "ArtifactInfo",
    "ColorAttribute",
    "DeltaHeader",
    "DispatchLease",
    "EventDraft",
    "EventListener",
    "EventLog",
    "EventRecord",
    "LabelCandidate",
    "LayoutObject",
    "LineageError",
    "MapperStats",
    "MemoryKind",
    "MemoryRecord",
    "MemoryRecordIn",
    "MergeEvent",
    "MissionRecord",
    "MissionWrite",
    "NamedPlace",
    "ObjectAttributes",
    "ObjectQuality",
    "ObjectStatus",
    "OutboxRecord",
    "Primitive",
    "ProposalRecord",
    "PublishWatcher",
    "Resolution",
    "ResolveMode",
    "ResolveStatus",
    "RobotPose",
    "SceneBounds",
    "SceneLayout",
    "SceneModel",
    "SceneModelError",
    "SceneObject",
    "SceneStore",
    "SceneStoreAPI",
    "SessionRecord",
    "SizeAttribute",
    "SnapshotValidationError",
    "SplatsHeader",
    "SplitEvent",
    "StoreRuntimeError",
    "StoreUnavailableError",
    "SupportAttribute",
    "UnknownObjectError",
    "UnknownVersionError",
    "Vec3",
    "VersionConflictError",
    "ViewScore",
    "WriterConflictError",
    "canonical_snapshot",
    "dominant_color",
    "evolve_snapshot",
    "make_snapshot",
    "migrate_document",
    "named_color",
    "open_store",
    "parse_snapshot",
    "record_bytes",
    "scene_model_json_schema",
    "srgb_to_lab",
    "unwatch_publishes",
    "watch_publishes",
    "with_attributes",
]
