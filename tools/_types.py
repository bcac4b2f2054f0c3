"""Small wire types shared by the tools' argument and result models.

Separate from ``scene_model`` on purpose: a storage or Scene Model change must not silently change
the tools' wire format. Coordinates are in the ``map`` frame, metres, z up.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

COORD_LIMIT_M = 10_000.0  # no map frame coordinate a client sends is larger (metres)
FiniteFloat = Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-COORD_LIMIT_M, le=COORD_LIMIT_M)]
Point = Annotated[
    list[Coord],
    Field(min_length=3, max_length=3, description="[x, y, z] in the map frame, metres"),
]
ObjectId = Annotated[int, Field(ge=0, le=2**31 - 1, description="persistent integer object id")]
ShortText = Annotated[str, Field(min_length=1, max_length=200)]
Viewpoint = Literal["robot", "operator"]
Reference = Viewpoint | Point


class ArgsModel(BaseModel):
    """Base of every tool argument model: unknown fields and type coercion are refused."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class ResultModel(BaseModel):
    """Base of every tool result model. Callers ask a result what it names (``named_ids``) and how
    to say it (``summary``) instead of dumping it to a dict and guessing keys."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def named_ids(self) -> list[int]:
        """The object ids this result names, most salient first (what a later "it" / "them" means)."""
        return []

    def summary(self) -> str:
        """A one-line reply to show or speak."""
        return "Done."


class Box(ArgsModel):
    """Axis-aligned box in the map frame."""

    min: Point
    max: Point

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        for axis, (lo, hi) in enumerate(zip(self.min, self.max, strict=True)):
            if lo > hi:
                raise ValueError(f"min[{axis}]={lo} must be <= max[{axis}]={hi}")
        return self


class BoxOut(ResultModel):
    min: list[float]
    max: list[float]


class Pose2D(ResultModel):
    """A planar pose on the floor: position and yaw (radians, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float


class ResolvedRef(ResultModel):
    """How an object id given by the caller was resolved through the merge lineage."""

    requested_id: int
    resolved_id: int
    via_merge: bool = Field(description="true when requested_id was absorbed and resolved_id is its survivor")
    scene_version: int = Field(description="the scene version that was read")
    chain: list[int] = Field(default_factory=list, description="ids visited, requested first")

    def named_ids(self) -> list[int]:
        return [self.resolved_id]


class ObjectBrief(ResultModel):
    """The compact view of an object that lists and searches return."""

    id: int
    label: str
    label_confidence: float
    centroid: list[float]
    aabb: BoxOut
    coverage: float
    psnr_db: float | None
    distance_m: float | None = Field(default=None, description="distance from the stated reference, if any")

    def named_ids(self) -> list[int]:
        return [self.id]

    def name(self) -> str:
        """``label id``, how a reply names the object."""
        return f"{self.label} {self.id}"
