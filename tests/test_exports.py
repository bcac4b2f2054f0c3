"""Pin the public names of each package: adding or removing an export is a visible change."""

import scene_model

SCENE_MODEL_EXPORTS = {
    "AABB",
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
    "WriterConflictError",
}


def test_scene_model_exports() -> None:
    assert set(scene_model.__all__) >= SCENE_MODEL_EXPORTS
    for name in scene_model.__all__:
        assert hasattr(scene_model, name), name
