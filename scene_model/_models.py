"""The Scene Model: the versioned, symbolic map that the mapper publishes every ~2 s.

These classes are the on-disk / on-wire JSON format (``SceneModel.model_dump_json()``) that the
headset and the agent read. Storage rows and API models are separate classes elsewhere.

Frames: every coordinate is in the ``map`` frame, metres, z up (gravity along -z). The floor is
the plane ``z = bounds.floor_z``. Yaw is the rotation about +z, radians, counter-clockwise from +x.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ._attributes import ObjectAttributes

SCHEMA_VERSION: Literal["1.1"] = "1.1"
# 1.0 -> 1.1: ``SceneObject.attributes`` (colour, size, support; absent in 1.0 documents, which
# validate unchanged and are upgraded on read, see ``migrate_document``)
OLD_SCHEMA_VERSIONS: tuple[str, ...] = ("1.0",)

Vec3 = tuple[float, float, float]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]


def _finite(v: Vec3, name: str) -> Vec3:
    if not all(math.isfinite(c) for c in v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class AABB(_Frozen):
    """Axis-aligned box in the map frame."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> AABB:
        _finite(self.min, "min")
        _finite(self.max, "max")
        if any(lo > hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError(f"min {self.min} must be <= max {self.max} on every axis")
        return self

    @property
    def center(self) -> Vec3:
        return (
            (self.min[0] + self.max[0]) / 2,
            (self.min[1] + self.max[1]) / 2,
            (self.min[2] + self.max[2]) / 2,
        )

    @property
    def size(self) -> Vec3:
        return (self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2])


class OBB(_Frozen):
    """Oriented box: ``center``, full side lengths ``extent``, and ``rotation`` R_map_box (row-major 3x3)."""

    center: Vec3
    extent: Vec3
    rotation: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @field_validator("extent")
    @classmethod
    def _non_negative(cls, v: Vec3) -> Vec3:
        if any(c < 0 or not math.isfinite(c) for c in v):
            raise ValueError(f"extent must be finite and >= 0, got {v}")
        return v


class LabelCandidate(_Frozen):
    label: str = Field(min_length=1)
    confidence: Unit


class ObjectStatus(StrEnum):
    ACTIVE = "active"
    ABSORBED = "absorbed"  # merged into another id (see MergeEvent)
    REMOVED = "removed"  # no longer in the map (false positive, object taken away)


class BaselineScore(_Frozen):
    """A view's rendering by a map the mapper held since before it took the view (a **baseline**: a
    frozen copy of the map, e.g. as it was when a reinspect mission started), over the same pixels as the
    view's score."""

    key: str = Field(
        min_length=1, max_length=200, description="what the baseline was held for (a reinspect mission's id)"
    )
    sse: float = Field(ge=0.0, description="squared error of the baseline map's rendering of the view")
    generation: int = Field(ge=0, description="frames the map had fused when the baseline was taken")

    @field_validator("sse")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError(f"must be finite, got {v}")
        return v


class ViewScore(_Frozen):
    """One view of the object's pool: the squared error of the map's latest rendering of the object's
    pixels in that view and, when the mapper made one, of its rendering of the view before it fused it
    (a novel-view prediction). Errors are summed over the pixels and the 3 colour channels, colours in
    [0, 1], so ``0 <= sse <= 3 * pixels``. A reader compares the same views across versions by ``view``."""

    view: int = Field(ge=0, description="the view's frame index (the mapper's)")
    timestamp: float = Field(description="the view's capture time (s, the mapper's frame clock)")
    pixels: int = Field(ge=1, description="the object's pixels in the view")
    sse: float = Field(ge=0.0, description="squared error of the latest rendering over those pixels")
    generation: int = Field(ge=0, description="frames the map had fused when it rendered the view")
    predicted_sse: float | None = Field(
        default=None,
        ge=0.0,
        description="squared error of the map's rendering of the view made before it fused the view's "
        "frame (None: no prediction was made)",
    )
    predicted_generation: int | None = Field(
        default=None, ge=0, description="frames the map had fused when it made that prediction"
    )
    baselines: tuple[BaselineScore, ...] = Field(
        default=(),
        max_length=8,
        description="the view rendered by each baseline map the mapper held when it took the view (distinct "
        "keys; empty: none held)",
    )

    @model_validator(mode="after")
    def _bounded(self) -> ViewScore:
        if not math.isfinite(self.timestamp):
            raise ValueError(f"timestamp must be finite, got {self.timestamp}")
        for name in ("sse", "predicted_sse"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v <= 3.0 * self.pixels + 1e-6):
                raise ValueError(f"{name} must be finite and <= 3 * pixels ({3 * self.pixels}), got {v}")
        if (self.predicted_sse is None) != (self.predicted_generation is None):
            raise ValueError("predicted_sse and predicted_generation come together")
        if self.predicted_generation is not None and self.predicted_generation > self.generation:
            raise ValueError(
                f"predicted_generation {self.predicted_generation} is after the rendering's {self.generation}"
            )
        keys = [b.key for b in self.baselines]
        if len(set(keys)) != len(keys):
            raise ValueError(f"baselines: duplicate keys {keys}")
        newest = self.generation if self.predicted_generation is None else self.predicted_generation
        for i, b in enumerate(self.baselines):
            if b.sse > 3.0 * self.pixels + 1e-6:
                raise ValueError(f"baselines[{i}].sse must be <= 3 * pixels ({3 * self.pixels}), got {b.sse}")
            if b.generation > newest:
                raise ValueError(
                    f"baselines[{i}].generation {b.generation} is after the view's map ({newest}): a baseline "
                    "is taken before the view"
                )
        return self


class ObjectQuality(_Frozen):
    """Rendering quality of the object: PSNR over its pixels in its recent views."""

    psnr_db: float | None = Field(
        default=None, description="PSNR (dB) over the object's pixels; None if never rendered"
    )
    views: int = Field(default=0, ge=0, description="number of views the PSNR was computed from")
    pixels: int = Field(default=0, ge=0, description="number of object pixels those views contained")
    last_observed: float | None = Field(default=None, description="timestamp (s) of the newest view")
    view_scores: tuple[ViewScore, ...] = Field(
        default=(),
        description="the pooled views one by one (empty: not published); when given, one per view "
        "(``views`` of them, ``pixels`` in all, distinct ``view`` ids)",
    )
    generation: int | None = Field(
        default=None,
        ge=0,
        description="frames the map had fused when these scores were read out (None: not published)",
    )

    @model_validator(mode="after")
    def _consistent(self) -> ObjectQuality:
        if self.psnr_db is not None and not math.isfinite(self.psnr_db):
            raise ValueError(f"psnr_db must be finite, got {self.psnr_db}")
        if self.view_scores:
            ids = [s.view for s in self.view_scores]
            if len(set(ids)) != len(ids):
                raise ValueError(f"view_scores: duplicate view ids {ids}")
            if len(ids) != self.views or sum(s.pixels for s in self.view_scores) != self.pixels:
                raise ValueError(
                    f"view_scores: {len(ids)} views / {sum(s.pixels for s in self.view_scores)} pixels "
                    f"differ from views {self.views} / pixels {self.pixels}"
                )
            if self.generation is not None and any(s.generation > self.generation for s in self.view_scores):
                raise ValueError(f"view_scores: a rendering is newer than generation {self.generation}")
        return self


class SceneObject(_Frozen):
    """One persistent object instance."""

    id: int = Field(ge=0, description="persistent integer id")
    label: str = Field(min_length=1)
    label_confidence: Unit
    candidate_labels: tuple[LabelCandidate, ...] = ()
    centroid: Vec3
    aabb: AABB
    obb: OBB | None = None
    coverage: Unit = Field(description="fraction of the object's surface observed")
    quality: ObjectQuality = ObjectQuality()
    first_seen: float = Field(ge=0.0, description="timestamp (s)")
    last_seen: float = Field(ge=0.0, description="timestamp (s)")
    status: ObjectStatus = ObjectStatus.ACTIVE
    attributes: ObjectAttributes | None = Field(
        default=None, description="measured colour, size and support (schema 1.1; None when not measured)"
    )

    @model_validator(mode="after")
    def _consistent(self) -> SceneObject:
        _finite(self.centroid, "centroid")
        if self.last_seen < self.first_seen:
            raise ValueError(f"last_seen {self.last_seen} < first_seen {self.first_seen}")
        return self


class MergeEvent(_Frozen):
    """``absorbed_id`` turned out to be ``survivor_id``; published at ``version``."""

    absorbed_id: int = Field(ge=0)
    survivor_id: int = Field(ge=0)
    version: int = Field(ge=1)
    evidence: Unit = Field(description="association score that justified the merge")

    @model_validator(mode="after")
    def _distinct(self) -> MergeEvent:
        if self.absorbed_id == self.survivor_id:
            raise ValueError(f"object {self.absorbed_id} cannot merge into itself")
        return self


class SplitEvent(_Frozen):
    """``source_id`` turned out to be several objects ``result_ids``; published at ``version``."""

    source_id: int = Field(ge=0)
    result_ids: tuple[int, ...] = Field(min_length=2)
    version: int = Field(ge=1)
    evidence: Unit

    @model_validator(mode="after")
    def _distinct(self) -> SplitEvent:
        if len(set(self.result_ids)) != len(self.result_ids):
            raise ValueError(f"result_ids must be distinct, got {self.result_ids}")
        return self


class MapperStats(_Frozen):
    frames: int = Field(default=0, ge=0)
    fps: float = Field(default=0.0, ge=0.0)
    pose_source: str = Field(
        default="external",
        description="what produced the newest pose: external, tracker, shadow, reloc, none",
    )
    localized: bool = Field(
        default=True,
        description="false while no pose source is trusted: the map is not localized, frames are not "
        "fused and robot goals are refused",
    )
    localization_state: str = Field(
        default="nominal", description="nominal, outage (primary lost, covered), not_localized, handback"
    )
    pose_confidence: float = Field(default=1.0, ge=0.0, le=1.0)
    frames_not_localized: int = Field(default=0, ge=0, description="frames dropped while not localized")


class RobotPose(_Frozen):
    """The robot base pose in the map frame."""

    position: Vec3
    yaw: float = 0.0
    timestamp: float = Field(default=0.0, ge=0.0)


class SceneBounds(_Frozen):
    aabb: AABB
    floor_z: float = 0.0

    @property
    def size(self) -> Vec3:
        return self.aabb.size


class SceneModel(_Frozen):
    """One published version of the map.

    ``merges``/``splits`` are the cumulative lineage: every event published at or before
    ``version``. Objects that were absorbed or removed stay listed with that ``status`` so that
    old references can be explained.
    """

    schema_version: Literal["1.1"] = SCHEMA_VERSION
    scene_id: str = Field(default="default", min_length=1)
    version: int = Field(ge=1)
    timestamp: float = Field(ge=0.0, description="publish time, seconds (wall clock or dataset clock)")
    frame_id: Literal["map"] = "map"
    bounds: SceneBounds
    gaussian_count: int = Field(default=0, ge=0)
    mapper: MapperStats = MapperStats()
    robot: RobotPose | None = None
    objects: tuple[SceneObject, ...] = ()
    merges: tuple[MergeEvent, ...] = ()
    splits: tuple[SplitEvent, ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _migrate(cls, data: object) -> object:
        return migrate_document(data)

    @model_validator(mode="after")
    def _unique_ids(self) -> SceneModel:
        seen: set[int] = set()
        for i, obj in enumerate(self.objects):
            if obj.id in seen:
                raise ValueError(f"objects[{i}].id: duplicate object id {obj.id}")
            seen.add(obj.id)
        for i, m in enumerate(self.merges):
            if m.version > self.version:
                raise ValueError(
                    f"merges[{i}].version: {m.version} is after the snapshot version {self.version}"
                )
        for i, s in enumerate(self.splits):
            if s.version > self.version:
                raise ValueError(
                    f"splits[{i}].version: {s.version} is after the snapshot version {self.version}"
                )
        return self

    def object(self, object_id: int) -> SceneObject | None:
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        return None

    @property
    def active_objects(self) -> tuple[SceneObject, ...]:
        return tuple(o for o in self.objects if o.status is ObjectStatus.ACTIVE)


def migrate_document(data: object) -> object:
    """Upgrade a Scene Model document of an older schema version to ``SCHEMA_VERSION`` (a dict in,
    a new dict out; anything else is returned for the validators to refuse). 1.0 -> 1.1 adds nothing
    but the optional ``attributes`` of objects, so the upgrade is the version stamp."""
    if isinstance(data, dict) and data.get("schema_version") in OLD_SCHEMA_VERSIONS:
        return {**data, "schema_version": SCHEMA_VERSION}
    return data
