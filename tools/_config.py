"""What the tools are configured with: data, not state (frozen pydantic models)."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ._robot import SimRobotConfig
from ._safety import SafetyConfig
from ._vlm import VLMConfig


class PlannerConfig(BaseModel):
    """The occupancy grid and the planner's settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    resolution_m: float = Field(default=0.05, ge=0.01, le=0.5, allow_inf_nan=False)
    max_cells: int = Field(default=4_000_000, ge=1, description="refuse maps whose grid would be larger")
    escape_m: float = Field(
        default=1.0,
        ge=0.0,
        le=2.0,
        allow_inf_nan=False,
        description="a robot standing inside the inflation may first move this far to the nearest free cell",
    )
    max_expansions: int = Field(default=2_000_000, ge=1, description="A* gives up (no path) after this many")


class CameraSpec(BaseModel):
    """The robot's camera as the viewpoint planner sees it (what the robot peers render with too:
    ``tools.robots._camera.CameraConfig`` extends it): image size, horizontal field of view, mount
    height above the floor and downward pitch; the camera looks along the robot's heading."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    width: int = Field(default=160, ge=16, le=1920)
    height: int = Field(default=120, ge=12, le=1080)
    hfov_deg: float = Field(default=75.0, gt=10.0, lt=170.0, allow_inf_nan=False)
    height_m: float = Field(default=1.0, gt=0.05, le=3.0, allow_inf_nan=False, description="above the floor")
    pitch_deg: float = Field(
        default=20.0, ge=-45.0, le=80.0, allow_inf_nan=False, description="down from horizontal"
    )

    @property
    def focal_px(self) -> float:
        return self.width / 2 / math.tan(math.radians(self.hfov_deg) / 2)


class ViewpointConfig(BaseModel):
    """Where inspect / reinspect missions may view an object from (``tools._viewpoints``): any
    direction on its free side, at a standoff from ``min_standoff_m`` up to the distance at which
    the object still spans ``min_object_px`` pixels (at least the mission's own standoff, at most
    ``max_standoff_m``), facing it, with the object in the camera's image and a line of sight on
    the map."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    camera: CameraSpec = CameraSpec()
    directions: int = Field(default=36, ge=4, le=360, description="directions tried around the object")
    min_standoff_m: float = Field(default=0.4, gt=0.0, le=10.0, allow_inf_nan=False)
    max_standoff_m: float = Field(default=3.0, gt=0.0, le=20.0, allow_inf_nan=False)
    standoff_step_m: float = Field(default=0.1, ge=0.01, le=1.0, allow_inf_nan=False)
    min_object_px: float = Field(
        default=24.0,
        gt=0.0,
        le=2000.0,
        allow_inf_nan=False,
        description="the object's image extent a view must give",
    )
    min_separation_deg: float = Field(
        default=60.0, ge=0.0, le=180.0, allow_inf_nan=False, description="between two views of one object"
    )
    angle_weight_m_per_rad: float = Field(
        default=0.4,
        ge=0.0,
        le=10.0,
        allow_inf_nan=False,
        description="how many metres of standoff away from the mission's own one a radian of direction is worth",
    )

    @model_validator(mode="after")
    def _range(self) -> ViewpointConfig:
        if self.min_standoff_m > self.max_standoff_m:
            raise ValueError("min_standoff_m must not exceed max_standoff_m")
        return self


class SearchConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    embeddings: bool = Field(default=True, description="use the MiniLM text embeddings (loaded lazily, once)")
    min_embedding_score: float = Field(default=0.45, ge=0.0, le=1.0)
    min_fuzzy_score: float = Field(default=80.0, ge=0.0, le=100.0)


class ToolConfig(BaseModel):
    """Everything the tools are configured with (data, not state)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scene_id: str = "default"
    proposal_ttl_s: float = Field(default=60.0, gt=0.0)
    default_standoff_m: float = 1.2
    near_radius_m: float = 1.5
    place_radius_m: float = Field(default=2.0, description="list_objects(region=...) radius around a place")
    history_limit: int = 200
    memory_cache_s: float = Field(
        default=0.0, ge=0.0, description="re-use the memory read for this long (own writes invalidate it)"
    )
    version_check_s: float = Field(
        default=0.0,
        ge=0.0,
        description="re-use the cached latest version for this long before asking the store again (0: every call)",
    )
    safety: SafetyConfig = SafetyConfig()
    robot: SimRobotConfig = SimRobotConfig()
    robot_id: str = Field(
        default="robot",
        min_length=1,
        max_length=200,
        description="the robot this server releases proposals to (one dispatcher per robot id)",
    )
    dispatch_wait_s: float = Field(
        default=5.0,
        gt=0.0,
        le=60.0,
        description="how long an acceptance in a worker that is not the dispatcher waits for the release",
    )
    planner: PlannerConfig = PlannerConfig()
    viewpoints: ViewpointConfig = ViewpointConfig()
    reinspect_wait_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description="how long after a reinspect mission arrives the map may take to show its new views",
    )
    search: SearchConfig = SearchConfig()
    vlm: VLMConfig = VLMConfig()
