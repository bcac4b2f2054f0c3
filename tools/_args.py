"""Argument models of every tool (the names are the contract in docs/tools.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ._types import ArgsModel, Box, FiniteFloat, ObjectId, Point, Reference, ShortText, Viewpoint

SortKey = Literal["id", "distance", "quality", "coverage", "label"]
Relation = Literal["near", "on", "under", "left_of", "right_of", "between", "nearest", "farthest", "distance"]
MissionName = Literal["approach", "inspect", "reinspect", "patrol"]

_TARGET_RELATIONS = {"near", "on", "under", "left_of", "right_of"}
_PAIR_RELATIONS = {"between", "distance"}


def _exactly_one(model: ArgsModel, names: tuple[str, ...]) -> None:
    given = [n for n in names if getattr(model, n) is not None]
    if len(given) != 1:
        raise ValueError(
            f"give exactly one of {', '.join(names)} (got {len(given)}: {', '.join(given) or 'none'})"
        )


# -- read -----------------------------------------------------------------------------------
class ListObjectsArgs(ArgsModel):
    label: ShortText | None = Field(default=None, description="exact label (case-insensitive)")
    labels: list[ShortText] | None = Field(
        default=None,
        max_length=50,
        description="any of these exact labels (a category: 'what furniture is there' -> its classes)",
    )
    region: ShortText | None = Field(default=None, description="a named place; objects within its radius")
    box: Box | None = Field(default=None, description="objects whose centroid lies inside this box")
    min_quality_db: FiniteFloat | None = None
    max_quality_db: FiniteFloat | None = None
    min_coverage: float | None = Field(default=None, ge=0.0, le=1.0)
    max_coverage: float | None = Field(default=None, ge=0.0, le=1.0)
    sort_by: SortKey = "id"
    reference: Reference | None = Field(
        default=None, description="'robot', 'operator' or a point; distances are measured from it"
    )
    limit: int = Field(default=50, ge=1, le=500)
    offset: int = Field(default=0, ge=0, le=100_000)

    @model_validator(mode="after")
    def _check(self) -> ListObjectsArgs:
        if self.sort_by == "distance" and self.reference is None:
            raise ValueError("sort_by='distance' needs a reference ('robot', 'operator' or a point)")
        if self.label is not None and self.labels is not None:
            raise ValueError("give label or labels, not both")
        return self


class FindObjectsArgs(ArgsModel):
    query: ShortText = Field(description="free text: a label, a synonym, a description, a misspelling")
    limit: int = Field(default=5, ge=1, le=50)


class DescribeObjectArgs(ArgsModel):
    object_id: ObjectId


class SpatialQueryArgs(ArgsModel):
    relation: Relation
    target_id: ObjectId | None = Field(default=None, description="the reference object")
    second_id: ObjectId | None = Field(default=None, description="the second object for between / distance")
    label: ShortText | None = Field(default=None, description="only return objects with this label")
    viewpoint: Viewpoint = Field(
        default="robot", description="whose left/right (and, without a target, whose nearest/farthest)"
    )
    radius_m: float | None = Field(default=None, gt=0.0, le=50.0, description="for 'near' (default 1.5 m)")
    limit: int = Field(default=10, ge=1, le=100)

    @model_validator(mode="after")
    def _check(self) -> SpatialQueryArgs:
        if self.relation in _TARGET_RELATIONS and self.target_id is None:
            raise ValueError(f"relation '{self.relation}' needs target_id")
        if self.relation in _PAIR_RELATIONS and (self.target_id is None or self.second_id is None):
            raise ValueError(f"relation '{self.relation}' needs target_id and second_id")
        if self.second_id is not None and self.relation not in _PAIR_RELATIONS:
            raise ValueError(f"second_id is only used by 'between' and 'distance', not '{self.relation}'")
        return self


class QualityReportArgs(ArgsModel):
    max_psnr_db: FiniteFloat = Field(default=22.0, description="objects below this PSNR are reported")
    max_coverage: float = Field(default=0.5, ge=0.0, le=1.0, description="objects below this coverage")
    limit: int = Field(default=10, ge=1, le=200)


class SceneSummaryArgs(ArgsModel):
    pass


class RecallArgs(ArgsModel):
    query: ShortText | None = Field(default=None, description="text to look for in the annotations")
    object_id: ObjectId | None = None
    place: ShortText | None = None


class MissionStatusArgs(ArgsModel):
    mission_id: ShortText | None = Field(
        default=None, description="a mission id; the current one when omitted"
    )


class AnswerVisualQuestionArgs(ArgsModel):
    question: str = Field(min_length=1, max_length=1000)
    object_id: ObjectId | None = Field(default=None, description="the object the question is about")
    image: str | None = Field(
        default=None,
        max_length=4_000_000,
        description="viewport image as a data URL or base64 PNG/JPEG; a plan view is rendered when omitted",
    )


# -- session --------------------------------------------------------------------------------
class HighlightObjectsArgs(ArgsModel):
    mode: Literal["set", "add", "clear"]
    object_ids: list[ObjectId] = Field(default_factory=list, max_length=500)

    @model_validator(mode="after")
    def _check(self) -> HighlightObjectsArgs:
        if self.mode == "clear" and self.object_ids:
            raise ValueError("mode 'clear' takes no object_ids")
        if self.mode == "add" and not self.object_ids:
            raise ValueError("mode 'add' needs at least one object id")
        return self


class SetViewpointArgs(ArgsModel):
    object_id: ObjectId | None = None
    point: Point | None = None

    @model_validator(mode="after")
    def _check(self) -> SetViewpointArgs:
        _exactly_one(self, ("object_id", "point"))
        return self


class RememberArgs(ArgsModel):
    text: str = Field(min_length=1, max_length=2000)
    object_id: ObjectId | None = None
    point: Point | None = None
    place: ShortText | None = Field(default=None, description="name a place; needs a point or an object")

    @model_validator(mode="after")
    def _check(self) -> RememberArgs:
        if self.object_id is not None and self.point is not None:
            raise ValueError("give object_id or point, not both")
        if self.object_id is None and self.point is None:
            raise ValueError("remember needs an object_id or a point (a place needs one of them too)")
        return self


class ForgetArgs(ArgsModel):
    memory_id: int | None = Field(default=None, ge=0)
    object_id: ObjectId | None = None
    place: ShortText | None = None

    @model_validator(mode="after")
    def _check(self) -> ForgetArgs:
        _exactly_one(self, ("memory_id", "object_id", "place"))
        return self


# -- robot ----------------------------------------------------------------------------------
class NavigateToArgs(ArgsModel):
    object_id: ObjectId | None = None
    point: Point | None = Field(default=None, description="a floor point in the map frame")
    place: ShortText | None = Field(default=None, description="a remembered named place")
    standoff_m: float = Field(default=1.2, ge=0.3, le=5.0, description="distance kept from the object")

    @model_validator(mode="after")
    def _check(self) -> NavigateToArgs:
        _exactly_one(self, ("object_id", "point", "place"))
        return self


class StartMissionArgs(ArgsModel):
    mission: MissionName
    target_ids: list[ObjectId] = Field(min_length=1, max_length=50)


class CancelMissionArgs(ArgsModel):
    mission_id: ShortText | None = Field(default=None, description="the mission to cancel; all when omitted")
