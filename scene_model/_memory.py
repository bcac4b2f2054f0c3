"""Operator memory: annotations on an object, a point or a named place, persisted in the store."""

from __future__ import annotations

from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field

from ._models import Vec3


class MemoryKind(StrEnum):
    OBJECT = "object"
    POINT = "point"
    PLACE = "place"  # a named place ("the charging dock"), with a point


class MemoryRecordIn(BaseModel):
    """What a client asks to remember."""

    model_config = ConfigDict(extra="forbid")

    session_id: str = Field(default="default", min_length=1)
    kind: MemoryKind
    text: str = Field(min_length=1, max_length=2000)
    object_id: int | None = Field(default=None, ge=0)
    point: Vec3 | None = None
    name: str | None = Field(default=None, min_length=1, max_length=200, description="place name")
    scene_version: int = Field(ge=0, description="scene version the annotation was made at")


class MemoryRecord(MemoryRecordIn):
    """A stored annotation."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int
    created_at: float
