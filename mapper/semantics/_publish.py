"""Publishing: instances + mapper state -> ``scene_model.SceneModel`` versions in the store.

``ScenePublisher.maybe_publish(sem, now, MapState(...))`` publishes when ``interval_s`` has passed on the chosen
clock (the dataset clock for recorded data, the wall clock live). Versions continue from the
store's latest one; lineage is cumulative: a merge or split is stamped with the version it is first
published at, and every later snapshot repeats it. Absorbed and removed instances stay listed with
their last published state and status, so references to them can be explained.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from scene_model import (
    AABB,
    MapperStats,
    MergeEvent,
    ObjectStatus,
    RobotPose,
    SceneBounds,
    SceneModel,
    SceneObject,
    SceneStoreAPI,
    SplitEvent,
    with_attributes,
)

from ._colors import fused_source, object_color
from ._semantic_mapper import ObjectState, SemanticMapper


class PublishConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    interval_s: float = Field(default=2.0, gt=0, description="seconds between published versions")
    clock: Literal["dataset", "wall"] = "dataset"
    scene_id: str = Field(default="default", min_length=1)
    use_label_splats: bool = True
    artifacts_interval_s: float | None = Field(
        default=6.0,
        gt=0,
        description="seconds between the mesh + Gaussians artefacts written beside a version (and always "
        "with the last one); None: never",
    )


def _scene_object(o: ObjectState, status: ObjectStatus | None = None) -> SceneObject:
    return SceneObject(
        id=o.id,
        label=o.label,
        label_confidence=o.label_confidence,
        candidate_labels=o.candidates,
        centroid=o.centroid,
        aabb=o.aabb,
        obb=o.obb,
        coverage=min(1.0, max(0.0, o.coverage)),
        quality=o.quality,
        first_seen=max(0.0, o.first_seen),
        last_seen=max(0.0, o.last_seen),
        status=status or o.status,
    )


@dataclass(frozen=True)
class MapState:
    """What a snapshot says beside its objects: the map's extent and floor, its Gaussians, the
    mapper's statistics and the robot."""

    bounds: AABB
    floor_z: float | None = None  # None: the bottom of ``bounds``
    gaussian_count: int = 0
    stats: MapperStats | None = None
    robot: RobotPose | None = None

    @classmethod
    def of(cls, snapshot: SceneModel) -> MapState:
        """The map state a mapper's own (object-less) snapshot carries (``Mapper.scene_model``)."""
        return cls(
            bounds=snapshot.bounds.aabb,
            floor_z=snapshot.bounds.floor_z,
            gaussian_count=snapshot.gaussian_count,
            stats=snapshot.mapper,
            robot=snapshot.robot,
        )


@dataclass(frozen=True)
class _Lineage:
    """The publisher's lineage state: the events published so far, how far each pending list of
    the instance map has been consumed, and the objects as last published."""

    merges: tuple[MergeEvent, ...] = ()
    splits: tuple[SplitEvent, ...] = ()
    merges_done: int = 0
    splits_done: int = 0
    published: dict[int, SceneObject] = field(default_factory=dict)


class ScenePublisher:
    """Turns a ``SemanticMapper``'s state into Scene Model versions."""

    def __init__(self, store: SceneStoreAPI, config: PublishConfig | None = None) -> None:
        self.store = store
        self.config = config or PublishConfig()
        latest = store.latest_version(self.config.scene_id)
        self.version = latest or 0
        self._last_publish: float | None = None
        self._lineage = _Lineage()
        self.published_versions: list[int] = []

    def _now(self, dataset_time: float) -> float:
        return dataset_time if self.config.clock == "dataset" else time.monotonic()

    def due(self, dataset_time: float) -> bool:
        now = self._now(dataset_time)
        return self._last_publish is None or now - self._last_publish >= self.config.interval_s

    def maybe_publish(
        self, sem: SemanticMapper, dataset_time: float, state: MapState, *, force: bool = False
    ) -> int | None:
        """Publish when due (or ``force``); returns the new version or None."""
        if not force and not self.due(dataset_time):
            return None
        self._last_publish = self._now(dataset_time)
        snap, lineage = self._prepare(sem, dataset_time, state)
        v = self.store.publish(snap)  # raises: nothing below runs, our lineage state is unchanged
        self._lineage = lineage
        self.version = v
        self.published_versions.append(v)
        return v

    def build(self, sem: SemanticMapper, dataset_time: float, state: MapState) -> SceneModel:
        """The next snapshot, without publishing it or changing the publisher's state."""
        return self._prepare(sem, dataset_time, state)[0]

    def _prepare(
        self, sem: SemanticMapper, dataset_time: float, state: MapState
    ) -> tuple[SceneModel, _Lineage]:
        """The next snapshot and the lineage state once it is published (under the mapper's lock)."""
        with getattr(sem, "lock", contextlib.nullcontext()):
            version = self.version + 1
            done = self._lineage
            published = done.published
            merges, splits = list(done.merges), list(done.splits)
            merges_done, splits_done = done.merges_done, done.splits_done
            inst = sem.instances
            current = {o.id: o for o in sem.objects(self.config.use_label_splats)}
            objects: dict[int, SceneObject] = {}
            # lineage first: an event is published only once both ends have a published state
            for m in inst.pending_merges[merges_done:]:
                # a survivor absorbed in turn since (a chain A -> B -> C pending at once): the event names
                # the final survivor, the one that is active in this snapshot
                survivor = inst.resolve(m.survivor_id) if m.survivor_id in inst.instances else m.survivor_id
                if survivor not in current:
                    if survivor not in published:
                        break  # wait for the survivor's first published state
                    # the survivor was published but is not active now (split, or no semantic points left):
                    # a merge needs an active survivor, so this one is never published; the absorbed id
                    # reads as removed (below). It raised LineageError in the store and stopped the mapper.
                    merges_done += 1
                    continue
                if m.absorbed_id not in published:
                    merges_done += 1  # never published: nothing to explain
                    continue
                merges.append(
                    MergeEvent(
                        absorbed_id=m.absorbed_id,
                        survivor_id=survivor,
                        version=version,
                        evidence=m.evidence,
                    )
                )
                merges_done += 1
            for s in inst.pending_splits[splits_done:]:
                if s.source_id not in published or any(r not in current for r in s.result_ids):
                    if any(r not in current for r in s.result_ids):
                        break
                    splits_done += 1
                    continue
                splits.append(
                    SplitEvent(
                        source_id=s.source_id, result_ids=s.result_ids, version=version, evidence=s.evidence
                    )
                )
                splits_done += 1
            for oid, o in current.items():
                objects[oid] = _scene_object(o)
            for oid, prev in published.items():
                if oid in objects:
                    continue
                status = inst.instances[oid].status if oid in inst.instances else ObjectStatus.REMOVED
                if status is ObjectStatus.ACTIVE:
                    status = ObjectStatus.REMOVED  # no longer has semantic points
                objects[oid] = prev.model_copy(update={"status": status})
            # an absorbed id whose merge is not published yet stays as it was last published
            published_merge_ids = {m.absorbed_id for m in merges}
            for oid, obj in list(objects.items()):
                if obj.status is ObjectStatus.ABSORBED and oid not in published_merge_ids:
                    objects[oid] = obj.model_copy(update={"status": ObjectStatus.REMOVED})
            bounds = state.bounds
            snap = SceneModel(
                scene_id=self.config.scene_id,
                version=version,
                timestamp=max(0.0, dataset_time),
                bounds=SceneBounds(
                    aabb=bounds, floor_z=bounds.min[2] if state.floor_z is None else state.floor_z
                ),
                gaussian_count=state.gaussian_count,
                mapper=state.stats or MapperStats(),
                robot=state.robot,
                objects=tuple(objects[k] for k in sorted(objects)),
                merges=tuple(merges),
                splits=tuple(splits),
            )
            # measured attributes: colour from the fused TSDF voxels of the object (else the observed
            # pixels, mapper/semantics/_colors.py), size and support from the boxes
            sampler = getattr(sem, "colors", None)
            fusion = fused_source(getattr(sem, "hooks", None))
            pts_of = getattr(sem, "object_points", None)
            colors = {}
            for oid in current:
                col = object_color(
                    oid,
                    sampler,
                    fusion,
                    (lambda i: pts_of(i, self.config.use_label_splats)[0]) if pts_of else None,
                )
                if col is not None:
                    colors[oid] = col
            snap = with_attributes(snap, colors)
        lineage = _Lineage(
            tuple(merges), tuple(splits), merges_done, splits_done, {o.id: o for o in snap.objects}
        )
        return snap, lineage
