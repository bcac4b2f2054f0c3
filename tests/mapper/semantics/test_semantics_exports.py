"""Pin the public names of mapper.semantics."""

import mapper.semantics

EXPORTS = {
    "AuditRequest", "AuditorError", "AuditorLoops", "AuditorResponseError", "AuditorStats",
    "AuditorUnavailableError", "Assignment", "ColorKeySegmenter", "Detection", "EmbeddingError",
    "FusionHooks", "GroundTruthSegmenter", "HttpSegmenter", "HttpVLMAuditor", "Instance",
    "InstanceConfig", "InstanceMap", "LabelSplatConfig", "LabelSplats", "LiveConfig",
    "LiveMappingHandle", "LiveMappingResult", "LocalAuditor", "MapHooks", "MapState", "MiniLMEmbedder",
    "ObjectState", "PendingMerge", "PendingSplit", "Proposal", "PublishConfig", "QualityTracker",
    "RunnerStats", "ScenePublisher", "SegmentInput", "SegmentRequest", "SegmentResponse",
    "Segmentation", "Segmenter", "SegmenterError", "SegmenterResponseError", "SegmenterRunner",
    "SegmenterUnavailableError", "SemanticMapper", "SemanticsConfig", "SemanticsError",
    "SemanticsInputError", "SynonymGate", "VLMAuditor", "Verdict", "Vocabulary", "VocabularyConfig",
    "VocabularyEvent", "WireMask", "aabb", "backproject", "backproject_reference", "centroid",
    "decode_png_b64", "encode_png_b64", "key_centers", "masked_sse", "normalize_label", "obb_pca",
    "obb_pca_reference", "psnr_from_sse", "resolve_source", "run_live_mapping", "segmentation_response",
    "start_live_mapping", "string_similarity", "surface_coverage", "voxel_keys",
    # the learned segmenter (mapper/semantics/_learned.py and the modules beside it)
    "COCO_LABELS", "LearnedBackendMissingError", "LearnedModelMissingError", "LearnedSegmenter",
    "LearnedSegmenterConfig", "ModelFetchError", "fetch_model", "model_files_present", "reported_labels",
    # reinspect baselines (mapper/semantics/_baselines.py, SemanticMapper.hold_baseline)
    "BaselineConfig", "BaselineMap", "FrozenHooks", "ReinspectBaselines",
}  # fmt: skip


def test_exports_are_pinned() -> None:
    assert set(mapper.semantics.__all__) == EXPORTS
    for name in EXPORTS:
        assert hasattr(mapper.semantics, name), name
