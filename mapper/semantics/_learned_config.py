"""The learned segmenter's configuration and the COCO vocabulary it reports in."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from ._model_fetch import ModelName

COCO_LABELS: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
    "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant",
    "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors",
    "teddy bear", "hair drier", "toothbrush",
)  # fmt: skip

INDOOR_LABELS: tuple[str, ...] = (
    "person", "bench", "backpack", "umbrella", "handbag", "suitcase", "bottle", "wine glass", "cup",
    "bowl", "chair", "couch", "potted plant", "bed", "dining table", "toilet", "tv", "laptop",
    "mouse", "remote", "keyboard", "cell phone", "microwave", "oven", "toaster", "sink",
    "refrigerator", "book", "clock", "vase", "teddy bear",
)  # fmt: skip
"""The COCO classes kept by default: things a robot meets indoors."""

DEFAULT_LABEL_MAP: dict[str, str] = {
    "couch": "sofa",
    "potted plant": "plant",
    "dining table": "table",
    "cell phone": "phone",
}
"""COCO name -> the project's class name (the bundled layouts' vocabulary)."""


class LearnedSegmenterConfig(BaseModel):
    """Everything the learned segmenter reads."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    model: ModelName = "centernet"
    model_dir: Path | None = Field(default=None, description="None = default_model_dir()")
    device: Literal["auto", "cpu", "cuda"] = Field(default="auto", description="auto = CUDA when present")
    threads: int | None = Field(
        default=1,
        ge=1,
        description="CPU threads for the graph, set in the calling thread only (OpenMP's setting is per "
        "thread) and restored after; None = torch's. 1 is 3-10x faster than 2 on a loaded 2-core machine",
    )
    min_score: float = Field(default=0.2, ge=0.0, le=1.0)
    nms_iou: float = Field(default=0.5, gt=0.0, le=1.0, description="per-class box NMS")
    cross_class_iou: float = Field(
        default=0.7, gt=0.0, le=1.0, description="boxes of different classes overlapping more: keep the best"
    )
    max_detections: int = Field(default=20, ge=1)
    min_box_px: int = Field(default=8, ge=1, description="boxes narrower/shorter than this are dropped")
    classes: tuple[str, ...] | None = Field(
        default=INDOOR_LABELS, description="COCO classes to report (COCO names); None = all 80"
    )
    label_map: dict[str, str] = Field(
        default_factory=lambda: dict(DEFAULT_LABEL_MAP), description="COCO name -> reported label"
    )
    mask: Literal["auto", "depth", "grabcut", "box"] = Field(
        default="auto", description="auto = depth when the request has depth, else grabcut"
    )
    strip_px: int = Field(default=4, ge=1, description="width of the background strips beside a box")
    depth_margin_m: float = Field(default=0.05, ge=0.0, description="nearer than the row background by")
    depth_margin_rel: float = Field(default=0.03, ge=0.0, description="... plus this fraction of it")
    min_mask_fraction: float = Field(
        default=0.15, ge=0.0, le=1.0, description="below this share of the box, use the depth band"
    )
    band_m: float = Field(default=0.12, gt=0.0, description="the fallback's depth band half-width")
    min_mask_px: int = Field(default=20, ge=1)


def reported_labels(config: LearnedSegmenterConfig | None = None) -> tuple[str, ...]:
    """The labels a config can report (its COCO classes through its label map): a closed vocabulary."""
    cfg = config or LearnedSegmenterConfig()
    return tuple(dict.fromkeys(cfg.label_map.get(c, c) for c in (cfg.classes or COCO_LABELS)))
