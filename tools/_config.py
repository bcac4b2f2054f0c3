"""What the tools are configured with: data, not state (frozen pydantic models)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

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
    reinspect_wait_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description="how long after a reinspect mission arrives the map may take to show its new views",
    )
    search: SearchConfig = SearchConfig()
    vlm: VLMConfig = VLMConfig()
