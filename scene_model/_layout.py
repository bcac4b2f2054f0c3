"""Ground-truth scene layouts: the documented, versioned format that the evaluation scenes are
written in and that the mapper's synthetic RGB-D renderer reads.

A layout is a room (floor at ``z = floor_z``, walls at the ``room`` box faces) with objects made
of one primitive each. Coordinates: ``map`` frame, metres, z up. ``yaw`` rotates the object about
+z around its ``center``; ``size`` is the full extent along the object's own x, y, z axes.
"""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ._models import AABB, OBB, Vec3

LAYOUT_SCHEMA_VERSION: Literal["1.0"] = "1.0"

RGB = tuple[float, float, float]


class Primitive(StrEnum):
    BOX = "box"
    CYLINDER = "cylinder"  # axis along the object's z; diameter = size[0] (size[1] must match)
    SPHERE = "sphere"  # diameter = size[0]


class LayoutObject(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int = Field(ge=0, description="ground-truth instance id (also the instance-mask value + 1)")
    label: str = Field(min_length=1, description="class name")
    center: Vec3
    size: Vec3 = Field(description="full extent along the object's own axes, metres")
    yaw: float = 0.0
    color: RGB = Field(description="linear RGB in [0, 1]")
    primitive: Primitive = Primitive.BOX
    texture: Literal["flat", "checker", "noise"] = "flat"
    attributes: dict[str, str] = Field(default_factory=dict, description="free text: material, state, ...")

    @model_validator(mode="after")
    def _valid(self) -> LayoutObject:
        if any(s <= 0 or not math.isfinite(s) for s in self.size):
            raise ValueError(f"size must be > 0, got {self.size}")
        if any(not 0.0 <= c <= 1.0 for c in self.color):
            raise ValueError(f"color must be in [0, 1], got {self.color}")
        return self

    def obb(self) -> OBB:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return OBB(
            center=self.center, extent=self.size, rotation=((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
        )

    def aabb(self) -> AABB:
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        hx = (c * self.size[0] + s * self.size[1]) / 2
        hy = (s * self.size[0] + c * self.size[1]) / 2
        hz = self.size[2] / 2
        x, y, z = self.center
        return AABB(min=(x - hx, y - hy, z - hz), max=(x + hx, y + hy, z + hz))


class NamedPlace(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    point: Vec3


class SceneLayout(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: Literal["1.0"] = LAYOUT_SCHEMA_VERSION
    name: str = Field(min_length=1)
    description: str = ""
    room: AABB = Field(description="the room's inside: floor at room.min z, ceiling at room.max z")
    wall_color: RGB = (0.85, 0.85, 0.8)
    floor_color: RGB = (0.55, 0.4, 0.3)
    objects: tuple[LayoutObject, ...] = ()
    places: tuple[NamedPlace, ...] = ()

    @model_validator(mode="after")
    def _unique(self) -> SceneLayout:
        ids = [o.id for o in self.objects]
        if len(ids) != len(set(ids)):
            raise ValueError("objects: duplicate ids")
        return self

    @property
    def floor_z(self) -> float:
        return self.room.min[2]

    @classmethod
    def load(cls, path: str | Path) -> SceneLayout:
        return cls.model_validate_json(Path(path).read_text())
