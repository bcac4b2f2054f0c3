"""Mapper configuration (nested pydantic models) and named presets, which are plain data in
``mapper/data/presets.json`` (partial configs merged over the defaults)."""

from __future__ import annotations

import json
from importlib import resources
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ._errors import ConfigError
from ._fusion import FusionConfig
from ._poses import GateConfig, PoseSourceKind
from ._tracking import TrackerConfig
from .datasets._frame import Intrinsics
from .gaussians._optimizer import GaussianConfig
from .localization._config import LocalizationConfig

Matrix4 = tuple[
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
]
IDENTITY: Matrix4 = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


class CameraConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    intrinsics: Intrinsics | None = Field(default=None, description="overrides the dataset's intrinsics")
    T_body_cam: Matrix4 = Field(
        default=IDENTITY, description="camera pose in the body frame that external poses track"
    )
    depth_scale: float | None = Field(default=None, gt=0, description="overrides the loader's depth scale")


class PoseConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    source: PoseSourceKind = PoseSourceKind.AUTO
    external_file: str | None = Field(default=None, description="TUM-format or .log; default: the dataset's")
    time_offset: float = Field(default=0.0, description="seconds added to frame time for external lookups")
    max_gap: float = Field(default=0.5, gt=0)
    tracker: TrackerConfig = TrackerConfig()
    localization: LocalizationConfig = Field(
        default_factory=LocalizationConfig, description="source='shadow': shadow tracker + relocalisation"
    )


class DatasetConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Literal["auto", "redwood", "tum", "replica", "rosbag", "synthetic"] = "auto"
    max_frames: int | None = Field(default=None, gt=0)
    stride: int = Field(default=1, gt=0)
    synthetic_frames: int = Field(default=240, gt=0)
    synthetic_width: int = Field(default=640, gt=0)
    synthetic_height: int = Field(default=480, gt=0)
    synthetic_noise: bool = True


class EvalConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    holdout_every: int = Field(default=8, gt=1, description="frames i % n == n-1 are held out")
    schedule: Literal["recording", "realtime"] = Field(
        default="recording",
        description="how `cogreal map` runs the Gaussian optimiser over a recording: 'recording' takes in "
        "every supervision view after its frame with gaussians.steps_per_view steps (no thread, nothing "
        "dropped: the result does not depend on the machine's load); 'realtime' runs the live pipeline's "
        "thread, which steps while it has time and drops the views it cannot take in. Live ingest "
        "(run_live_mapping, ROS 2) always uses the thread.",
    )
    final_optimise_steps: int = Field(default=300, ge=0, description="optimisation steps after ingest")
    final_optimise_seconds: float | None = Field(
        default=None,
        ge=0,
        description="wall-clock cap on the optimisation after ingest (None: none; a cap makes the result "
        "depend on the machine's load)",
    )
    comparison_images: int = Field(default=3, ge=0)


class MapperConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    preset: str = "default"
    dataset: DatasetConfig = DatasetConfig()
    camera: CameraConfig = CameraConfig()
    pose: PoseConfig = PoseConfig()
    fusion: FusionConfig = FusionConfig()
    gaussians: GaussianConfig = GaussianConfig()
    gate: GateConfig = GateConfig()
    eval: EvalConfig = EvalConfig()


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def preset_names() -> list[str]:
    return sorted(_presets())


def _presets() -> dict[str, dict[str, Any]]:
    raw = resources.files("mapper").joinpath("data", "presets.json").read_text()
    data: dict[str, dict[str, Any]] = json.loads(raw)
    return {k: v for k, v in data.items() if not k.startswith("_")}


def load_preset(name: str, overrides: dict[str, Any] | None = None) -> MapperConfig:
    presets = _presets()
    if name not in presets:
        raise ConfigError("preset", f"unknown preset {name!r}; known: {', '.join(sorted(presets))}")
    merged = _merge(MapperConfig(preset=name).model_dump(mode="json"), presets[name])
    if overrides:
        merged = _merge(merged, overrides)
    try:
        return MapperConfig.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(".".join(str(p) for p in err["loc"]), err["msg"]) from exc
