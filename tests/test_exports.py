"""Pin the public names of each package: adding or removing an export is a visible change."""

import scene_model

SCENE_MODEL_EXPORTS = {
    "PublishWatcher",
    "watch_publishes",
    "unwatch_publishes",
    "ArtifactWatcher",
    "watch_artifacts",
    "unwatch_artifacts",
    "AgentStateStore",
    "BaselineScore",
    "DispatchLease",
    "EventListener",
    "EventLog",
    "EventDraft",
    "EventRecord",
    "MissionBrief",
    "MissionRecord",
    "MissionWrite",
    "OutboxRecord",
    "ProposalRecord",
    "SessionRecord",
    "COLOR_NAMES",
    "COLOR_TABLE",
    "ColorAttribute",
    "ObjectAttributes",
    "SizeAttribute",
    "SupportAttribute",
    "dominant_color",
    "named_color",
    "srgb_to_lab",
    "with_attributes",
    "migrate_document",
    "AABB",
    "ARTIFACT_KINDS",
    "Artifact",
    "ArtifactInfo",
    "LAYOUT_SCHEMA_VERSION",
    "OBB",
    "SCHEMA_VERSION",
    "LabelCandidate",
    "LayoutObject",
    "LineageError",
    "MapperStats",
    "MemoryKind",
    "MemoryRecord",
    "MemoryRecordIn",
    "MergeEvent",
    "NamedPlace",
    "ObjectQuality",
    "ObjectStatus",
    "Primitive",
    "Resolution",
    "ResolveMode",
    "ResolveStatus",
    "RobotPose",
    "SceneBounds",
    "SceneLayout",
    "SceneModel",
    "SceneModelError",
    "SceneObject",
    "SceneStoreAPI",
    "SnapshotValidationError",
    "SplitEvent",
    "StoreRuntimeError",
    "StoreUnavailableError",
    "UnknownObjectError",
    "UnknownVersionError",
    "Vec3",
    "VersionConflictError",
    "ViewScore",
    "WriterConflictError",
    "DEFAULT_URL",
    "STORE_SCHEMA_VERSION",
    "SceneStore",
    "canonical_snapshot",
    "evolve_snapshot",
    "make_snapshot",
    "open_store",
    "parse_snapshot",
    "scene_model_json_schema",
    "DELTA_TYPE",
    "DeltaHeader",
    "SPLATS_TYPE",
    "SplatsHeader",
    "record_bytes",
}


def test_scene_model_exports() -> None:
    assert set(scene_model.__all__) == SCENE_MODEL_EXPORTS
    for name in scene_model.__all__:
        assert hasattr(scene_model, name), name


def test_server_exports_load_lazily() -> None:
    import subprocess
    import sys

    import server

    assert set(server.__all__) == {
        "DEV_TOKENS", "AuthenticationError", "BadRequestError", "PayloadTooLargeError", "PermissionDeniedError",
        "RegistryMCPServer", "Role", "ServerError", "ServerSettings", "create_app", "require_role", "require_tool",
        "role_from_header",
    }  # fmt: skip
    for name in server.__all__:
        assert getattr(server, name) is not None, name
    # `cogreal` starts without importing FastAPI
    code = "import sys, server.cli; print('fastapi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
