"""One Scene Model snapshot plus the indexes the tools use (built lazily, once per version)."""

from __future__ import annotations

from functools import cached_property
from typing import Any

from scene_model import SceneModel, SceneObject

from ._convert import brief
from ._inventory import SceneArrays
from ._search import SearchIndex, group_objects
from ._types import ObjectBrief


class SceneView:
    """One snapshot plus the indexes the tools use (built once per version)."""

    def __init__(self, scene: SceneModel) -> None:
        self.scene = scene
        self.version = scene.version
        self.by_id: dict[int, SceneObject] = {o.id: o for o in scene.objects}
        self.active: tuple[SceneObject, ...] = scene.active_objects
        self._briefs: dict[int, ObjectBrief] = {}

    def brief(self, o: SceneObject, distance_m: float | None = None) -> ObjectBrief:
        """``tools._convert.brief(o, distance_m)``, built once per object of this version (then copied
        with the distance): the wire models are frozen, so a version's briefs can be shared."""
        if self.by_id.get(o.id) is not o:  # not this version's object (e.g. a store lookup)
            return brief(o, distance_m)
        b = self._briefs.get(o.id)
        if b is None:
            b = self._briefs[o.id] = brief(o)
        return b if distance_m is None else b.model_copy(update={"distance_m": round(distance_m, 4)})

    @cached_property
    def arrays(self) -> SceneArrays:
        return SceneArrays(self.active)

    @cached_property
    def search_groups(self) -> dict[Any, list[SceneObject]]:
        return group_objects(self.active)

    @cached_property
    def search_index(self) -> SearchIndex:
        return SearchIndex(self.active)

    @cached_property
    def labels(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.active:
            out[o.label] = out.get(o.label, 0) + 1
        return dict(sorted(out.items()))
