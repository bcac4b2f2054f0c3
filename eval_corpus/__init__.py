"""CognitiveReality: the evaluation corpus: four synthetic scenes and two recorded from the mapper's
real output (ground-truth layout + online Scene Model versions), the case format and its generator.
See docs/agent_benchmark.md."""

from ._errors import CaseFormatError, CorpusError, SceneFormatError
from ._scenes import (
    SCENE_FORMAT_VERSION,
    EvalScene,
    MapEvent,
    SceneMeta,
    associate,
    box_iou,
    derive_events,
    load_scene,
    load_scenes,
)

__all__ = [
    "SCENE_FORMAT_VERSION",
    "CaseFormatError",
    "CorpusError",
    "EvalScene",
    "MapEvent",
    "SceneFormatError",
    "SceneMeta",
    "associate",
    "box_iou",
    "derive_events",
    "load_scene",
    "load_scenes",
]
