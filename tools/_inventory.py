"""Selecting and ordering objects for ``list_objects`` and nearest-neighbour lookups.

``select_fast`` (numpy, over arrays built once per scene version) is what the tool runs;
``select_reference`` is the readable per-object version that tests compare it against. Both
return the matching objects in order with their horizontal distance from the reference point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scene_model import SceneObject

from ._args import ListObjectsArgs
from ._boxes import box_gap


@dataclass(frozen=True)
class Selection:
    pool: Sequence[SceneObject]
    order: list[int]  # positions into ``pool`` of every match, in order
    distances: list[float] | None  # horizontal distance from the reference, same order
    counts: dict[str, int]  # label -> count among the matches, sorted by label

    @property
    def total(self) -> int:
        return len(self.order)

    def ids(self) -> list[int]:
        return [self.pool[i].id for i in self.order]

    def page(self, offset: int, limit: int) -> list[tuple[SceneObject, float | None]]:
        sl = range(offset, min(offset + limit, len(self.order)))
        return [(self.pool[self.order[k]], None if self.distances is None else self.distances[k]) for k in sl]


class SceneArrays:
    """Column arrays of the active objects of one snapshot (built lazily, once per version)."""

    def __init__(self, active: tuple[SceneObject, ...]) -> None:
        self.objects = active
        n = len(active)
        self.ids = np.array([o.id for o in active], dtype=np.int64)  # [N]
        self.centroid = np.array([o.centroid for o in active], dtype=np.float64).reshape(
            n, 3
        )  # [N, 3] map frame
        self.bmin = np.array([o.aabb.min for o in active], dtype=np.float64).reshape(n, 3)  # [N, 3]
        self.bmax = np.array([o.aabb.max for o in active], dtype=np.float64).reshape(n, 3)  # [N, 3]
        self.psnr = np.array(
            [o.quality.psnr_db if o.quality.psnr_db is not None else np.nan for o in active], dtype=np.float64
        )  # [N], NaN = never rendered
        self.coverage = np.array([o.coverage for o in active], dtype=np.float64)  # [N]
        self.labels = np.array([o.label for o in active], dtype=object)  # [N]

    @cached_property
    def labels_lower(self) -> np.ndarray:
        return np.array([o.label.lower() for o in self.objects], dtype=object)

    @cached_property
    def unique_labels(self) -> list[str]:
        return sorted(set(self.labels.tolist()))

    @cached_property
    def label_rank(self) -> np.ndarray:
        rank = {lab: i for i, lab in enumerate(self.unique_labels)}
        return np.array([rank[lab] for lab in self.labels.tolist()], dtype=np.int64)


def _mask(arr: SceneArrays, a: ListObjectsArgs, place: list[float] | None, place_radius: float) -> np.ndarray:
    m = np.ones(len(arr.objects), dtype=bool)
    if a.label is not None:
        m &= arr.labels_lower == a.label.strip().lower()
    if a.labels is not None:
        m &= np.isin(arr.labels_lower, [lab.strip().lower() for lab in a.labels])
    if place is not None:
        m &= np.hypot(arr.centroid[:, 0] - place[0], arr.centroid[:, 1] - place[1]) <= place_radius
    if a.box is not None:
        lo, hi = np.array(a.box.min), np.array(a.box.max)
        m &= np.all((arr.centroid >= lo) & (arr.centroid <= hi), axis=1)
    rendered = ~np.isnan(arr.psnr)
    with np.errstate(invalid="ignore"):
        if a.min_quality_db is not None:
            m &= rendered & (arr.psnr >= a.min_quality_db)
        if a.max_quality_db is not None:
            m &= rendered & (arr.psnr <= a.max_quality_db)
    if a.min_coverage is not None:
        m &= arr.coverage >= a.min_coverage
    if a.max_coverage is not None:
        m &= arr.coverage <= a.max_coverage
    return m


def select_fast(
    arr: SceneArrays,
    a: ListObjectsArgs,
    ref: list[float] | None,
    place: list[float] | None,
    place_radius: float,
) -> Selection:
    idx = np.nonzero(_mask(arr, a, place, place_radius))[0]
    ids = arr.ids[idx]
    dist = np.hypot(arr.centroid[idx, 0] - ref[0], arr.centroid[idx, 1] - ref[1]) if ref is not None else None
    if a.sort_by == "distance":
        assert dist is not None
        order = np.lexsort((ids, dist))
    elif a.sort_by == "quality":
        order = np.lexsort((ids, np.where(np.isnan(arr.psnr[idx]), -np.inf, arr.psnr[idx])))
    elif a.sort_by == "coverage":
        order = np.lexsort((ids, arr.coverage[idx]))
    elif a.sort_by == "label":
        order = np.lexsort((ids, arr.label_rank[idx]))
    else:
        order = np.argsort(ids, kind="stable")
    sel = idx[order]
    hist = np.bincount(arr.label_rank[idx], minlength=len(arr.unique_labels)).tolist()
    counts = {lab: n for lab, n in zip(arr.unique_labels, hist, strict=True) if n}
    return Selection(
        pool=arr.objects,
        order=sel.tolist(),
        distances=None if dist is None else dist[order].tolist(),
        counts=counts,
    )


def select_reference(
    active: tuple[SceneObject, ...], a: ListObjectsArgs, ref: list[float] | None, place: list[float] | None,
    place_radius: float,
) -> Selection:  # fmt: skip
    """The readable version of ``select_fast``: filter, then sort, one object at a time."""

    def planar(p: tuple[float, float, float], q: list[float]) -> float:
        return math.hypot(p[0] - q[0], p[1] - q[1])

    objs = list(active)
    if a.label is not None:
        objs = [o for o in objs if o.label.lower() == a.label.strip().lower()]
    if a.labels is not None:
        objs = [o for o in objs if o.label.lower() in {lab.strip().lower() for lab in a.labels}]
    if place is not None:
        objs = [o for o in objs if planar(o.centroid, place) <= place_radius]
    if a.box is not None:
        lo, hi = a.box.min, a.box.max
        objs = [o for o in objs if all(lo[i] <= o.centroid[i] <= hi[i] for i in range(3))]
    if a.min_quality_db is not None:
        objs = [o for o in objs if o.quality.psnr_db is not None and o.quality.psnr_db >= a.min_quality_db]
    if a.max_quality_db is not None:
        objs = [o for o in objs if o.quality.psnr_db is not None and o.quality.psnr_db <= a.max_quality_db]
    if a.min_coverage is not None:
        objs = [o for o in objs if o.coverage >= a.min_coverage]
    if a.max_coverage is not None:
        objs = [o for o in objs if o.coverage <= a.max_coverage]
    dists = {o.id: planar(o.centroid, ref) for o in objs} if ref is not None else {}
    if a.sort_by == "distance":
        objs.sort(key=lambda o: (dists[o.id], o.id))
    elif a.sort_by == "quality":
        objs.sort(key=lambda o: (o.quality.psnr_db if o.quality.psnr_db is not None else -math.inf, o.id))
    elif a.sort_by == "coverage":
        objs.sort(key=lambda o: (o.coverage, o.id))
    elif a.sort_by == "label":
        objs.sort(key=lambda o: (o.label, o.id))
    else:
        objs.sort(key=lambda o: o.id)
    counts: dict[str, int] = {}
    for o in objs:
        counts[o.label] = counts.get(o.label, 0) + 1
    return Selection(
        pool=objs,
        order=list(range(len(objs))),
        distances=[dists[o.id] for o in objs] if ref is not None else None,
        counts=dict(sorted(counts.items())),
    )


def nearest_fast(arr: SceneArrays, target: SceneObject, k: int) -> list[tuple[float, SceneObject]]:
    """The ``k`` active objects with the smallest box gap to ``target`` (ties by id)."""
    lo, hi = np.array(target.aabb.min), np.array(target.aabb.max)
    gap = np.maximum(0.0, np.maximum(arr.bmin - hi, lo - arr.bmax))  # [N, 3]
    d = np.sqrt((gap * gap).sum(axis=1))
    keep = arr.ids != target.id
    idx = np.nonzero(keep)[0]
    if 0 < k < len(idx):  # only the objects no farther than the k-th smallest gap are sorted (ties by id)
        kth = np.partition(d[idx], k - 1)[k - 1]
        idx = idx[d[idx] <= kth]
    order = idx[np.lexsort((arr.ids[idx], d[idx]))][:k]
    return [(float(d[i]), arr.objects[i]) for i in order.tolist()]


def nearest_reference(
    active: tuple[SceneObject, ...], target: SceneObject, k: int
) -> list[tuple[float, SceneObject]]:
    others = [(box_gap(target.aabb, o.aabb), o) for o in active if o.id != target.id]
    return sorted(others, key=lambda t: (t[0], t[1].id))[:k]
