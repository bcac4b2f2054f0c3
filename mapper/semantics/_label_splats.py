"""Label Splats: frozen, semantic-only points on the reconstructed surface.

A semantic pixel (inside a detection assigned to instance ``i``) is lifted through the *surface*
depth: the TSDF raycast depth when the mapper supplies it, so the point lies on the SDF zero
crossing, or the sensor depth otherwise. Its ``splat_voxel`` cell becomes a candidate; when a second,
independent view (a different frame whose camera moved at least ``min_baseline_m`` or turned
``min_angle_deg``) puts a point of the same instance in the same cell, a Label Splat is created there
at the mean of the two surface points. A view of another instance resets the candidate. A candidate
that ``uncontested_after`` further segmented views neither confirmed nor contradicted becomes a Label
Splat at its one surface point (the surfaces only one segmented view saw: small, thin and one-sided
objects; at 2 Hz a 240-frame orbit has 16 segmentations and a plant is in 4 of them).

Label Splats are never optimised and are not Gaussians of the photometric rasterizer: they live
here, apart from the mapper's appearance Gaussians, and serve centroids, boxes, coverage and
highlighting (``points_of``). Each carries ``instance_id`` (resolved through merges on read).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from ._errors import SemanticsInputError
from ._lift import voxel_keys

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class LabelSplatConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    splat_voxel: float = Field(
        default=0.02, gt=0, description="one Label Splat per cell of this size, metres"
    )
    min_baseline_m: float = Field(
        default=0.05, ge=0, description="camera motion that makes a second view independent"
    )
    min_angle_deg: float = Field(default=5.0, ge=0)
    radius: float = Field(default=0.012, gt=0, description="display radius of a splat, metres")
    uncontested_after: int | None = Field(
        default=4,
        ge=1,
        description="segmented views after which a one-view candidate no view contradicted becomes a "
        "Label Splat (None: two views always needed)",
    )


class _Candidate:
    __slots__ = ("cam", "frame", "instance", "point", "view")

    def __init__(self, instance: int, frame: int, cam: F64, point: F64, view: int = 0) -> None:
        self.instance, self.frame, self.cam, self.point = instance, frame, cam, point
        self.view = view


class LabelSplats:
    """The Label Splat layer (append-only except for instance id remapping).

    ``observe`` is vectorised (sorted key arrays; independence computed once per earlier view);
    ``LabelSplatsReference`` is the per-cell loop it is tested against."""

    def __init__(self, config: LabelSplatConfig | None = None) -> None:
        self.config = config or LabelSplatConfig()
        self._skeys = np.zeros(0, np.int64)  # sorted cell keys holding a splat
        self._pos_chunks: list[F64] = []
        self._inst_chunks: list[I64] = []
        self._pos_cache: F64 | None = None
        self._inst_cache: I64 | None = None
        self._n = 0
        # candidates: sorted cell key, instance, view id, point
        self._ck = np.zeros(0, np.int64)
        self._ci = np.zeros(0, np.int64)
        self._cv = np.zeros(0, np.int64)
        self._cp = np.zeros((0, 3), np.float64)
        self._view_frame: list[int] = []
        self._view_cam: list[F64] = []
        self.conflicts = 0

    def __len__(self) -> int:
        return self._n

    @property
    def positions(self) -> F64:
        """``[N, 3] float64`` map frame."""
        if self._pos_cache is None or self._pos_cache.shape[0] != self._n:
            self._pos_cache = (
                np.concatenate(self._pos_chunks) if self._pos_chunks else np.zeros((0, 3), np.float64)
            )
            self._pos_chunks = [self._pos_cache] if self._n else []
        return self._pos_cache

    def _ids(self) -> I64:
        if self._inst_cache is None or self._inst_cache.shape[0] != self._n:
            self._inst_cache = (
                np.concatenate(self._inst_chunks) if self._inst_chunks else np.zeros(0, np.int64)
            )
            self._inst_chunks = [self._inst_cache] if self._n else []
        return self._inst_cache

    def instance_ids(self, resolve: Callable[[int], int] | None = None) -> I64:
        """``[N] int64`` instance id per splat, followed through merges by ``resolve``."""
        ids = self._ids()
        if resolve is None or ids.size == 0:
            return ids.copy()
        uniq, inv = np.unique(ids, return_inverse=True)
        lut = np.fromiter((resolve(int(u)) for u in uniq), dtype=np.int64, count=uniq.size)
        out: I64 = lut[inv]
        return out

    def _independent_views(self, views: I64, cam: F64, frame: int) -> npt.NDArray[np.bool_]:
        """Per earlier view id: is ``(cam, frame)`` an independent second view of it?"""
        cfg = self.config
        out = np.zeros(views.size, dtype=bool)
        for n, v in enumerate(views.tolist()):
            if self._view_frame[v] == frame:
                continue
            a = self._view_cam[v]
            if float(np.linalg.norm(a[:3, 3] - cam[:3, 3])) >= cfg.min_baseline_m:
                out[n] = True
                continue
            c = float(np.clip((np.trace(a[:3, :3].T @ cam[:3, :3]) - 1) / 2, -1.0, 1.0))
            out[n] = math.degrees(math.acos(c)) >= cfg.min_angle_deg
        return out

    def observe(self, points: F64, instance_ids: I64, frame_index: int, T_world_cam: F64) -> int:
        """Offer one view's semantic surface points (``[N, 3]``, instance id per point). Returns new splats."""
        if not self.config.enabled:
            return 0
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ids = np.asarray(instance_ids, dtype=np.int64).reshape(-1)
        if ids.shape[0] != pts.shape[0]:
            raise SemanticsInputError("instance_ids", f"{ids.shape[0]} ids for {pts.shape[0]} points")
        if pts.shape[0] == 0:
            return 0
        keys = voxel_keys(pts, self.config.splat_voxel)
        # one representative point per (cell, instance) of this view: the first
        order = np.lexsort((ids, keys))
        k_sorted, i_sorted = keys[order], ids[order]
        first = np.ones(k_sorted.size, dtype=bool)
        first[1:] = (k_sorted[1:] != k_sorted[:-1]) | (i_sorted[1:] != i_sorted[:-1])
        sel = order[first]
        sk, si, sp = keys[sel], ids[sel], pts[sel]
        # rank of each entry within its cell (a cell seen with two instances: processed in id order)
        new_cell = np.ones(sk.size, dtype=bool)
        new_cell[1:] = sk[1:] != sk[:-1]
        start = np.maximum.accumulate(np.where(new_cell, np.arange(sk.size), 0))
        rank = np.arange(sk.size) - start
        cam = np.asarray(T_world_cam, dtype=np.float64)
        view = len(self._view_frame)
        self._view_frame.append(int(frame_index))
        self._view_cam.append(cam.copy())
        added = 0
        for r in range(int(rank.max()) + 1):
            m = rank == r
            added += self._observe_round(sk[m], si[m], sp[m], view, cam, int(frame_index))
        return added + self._promote_uncontested(view)

    def _promote_uncontested(self, view: int) -> int:
        n = self.config.uncontested_after
        if n is None or self._ck.size == 0:
            return 0
        old = self._cv <= view - n
        k = int(old.sum())
        if k == 0:
            return 0
        self._pos_chunks.append(self._cp[old].copy())
        self._inst_chunks.append(self._ci[old].copy())
        self._n += k
        self._skeys = np.sort(np.concatenate([self._skeys, self._ck[old]]))
        keep = ~old
        self._ck, self._ci, self._cv, self._cp = (
            self._ck[keep],
            self._ci[keep],
            self._cv[keep],
            self._cp[keep],
        )
        return k

    def _observe_round(self, k: I64, iid: I64, p: F64, view: int, cam: F64, frame: int) -> int:
        # distinct cells; cells that already hold a splat are final
        if self._skeys.size:
            pos = np.clip(np.searchsorted(self._skeys, k), 0, self._skeys.size - 1)
            free = self._skeys[pos] != k
            k, iid, p = k[free], iid[free], p[free]
        if k.size == 0:
            return 0
        if self._ck.size:
            pos = np.clip(np.searchsorted(self._ck, k), 0, self._ck.size - 1)
            has = self._ck[pos] == k
        else:
            pos = np.zeros(k.size, np.int64)
            has = np.zeros(k.size, dtype=bool)
        same = has & (self._ci[pos] == iid) if self._ck.size else has
        conflict = has & ~same
        self.conflicts += int(conflict.sum())
        promote = np.zeros(k.size, dtype=bool)
        if same.any():
            cv = self._cv[pos[same]]
            uv, inv = np.unique(cv, return_inverse=True)
            promote[same] = self._independent_views(uv, cam, frame)[inv]
        # new splats at the mean of the two surface points
        n_new = int(promote.sum())
        if n_new:
            newpos = (self._cp[pos[promote]] + p[promote]) / 2.0
            self._pos_chunks.append(newpos)
            self._inst_chunks.append(iid[promote].copy())
            self._n += n_new
            self._skeys = np.sort(np.concatenate([self._skeys, k[promote]]))
        # candidates: drop the promoted and the conflicting ones, (re)insert new and conflicting ones
        drop = promote | conflict
        keep = np.ones(self._ck.size, dtype=bool)
        keep[pos[drop]] = False
        ins = ~has | conflict
        ck = np.concatenate([self._ck[keep], k[ins]])
        o = np.argsort(ck, kind="stable")
        self._ck = ck[o]
        self._ci = np.concatenate([self._ci[keep], iid[ins]])[o]
        self._cv = np.concatenate([self._cv[keep], np.full(int(ins.sum()), view, np.int64)])[o]
        self._cp = np.concatenate([self._cp[keep], p[ins]])[o]
        return n_new

    def points_of(self, instance_id: int, resolve: Callable[[int], int] | None = None) -> F64:
        """``[M, 3]`` splat positions of one (resolved) instance: the highlight set."""
        ids = self.instance_ids(resolve)
        return self.positions[ids == instance_id] if ids.size else np.zeros((0, 3))

    def points_by_instance(self, resolve: Callable[[int], int] | None = None) -> dict[int, F64]:
        """``points_of`` of every (resolved) instance at once, each in the same order: one sort instead
        of one pass over all splats per object."""
        ids = self.instance_ids(resolve)
        if ids.size == 0:
            return {}
        order = np.argsort(ids, kind="stable")
        sid = ids[order]
        cut = np.flatnonzero(sid[1:] != sid[:-1]) + 1
        pos = self.positions[order]
        starts = np.concatenate([[0], cut])
        return {int(sid[a]): p for a, p in zip(starts.tolist(), np.split(pos, cut), strict=True)}


class LabelSplatsReference:
    """Slow oracle for ``LabelSplats``: the readable per-cell loop (same rule, same results)."""

    def __init__(self, config: LabelSplatConfig | None = None) -> None:
        self.config = config or LabelSplatConfig()
        self._keys: dict[int, int] = {}  # cell key -> splat index
        self._pos: list[F64] = []
        self._inst: list[int] = []
        self._cand: dict[int, _Candidate] = {}
        self.conflicts = 0
        self._views = 0

    def __len__(self) -> int:
        return len(self._inst)

    @property
    def positions(self) -> F64:
        """``[N, 3] float64`` map frame."""
        return np.asarray(self._pos, dtype=np.float64).reshape(-1, 3)

    def instance_ids(self, resolve: Callable[[int], int] | None = None) -> I64:
        """``[N] int64`` instance id per splat, followed through merges by ``resolve``."""
        ids = np.asarray(self._inst, dtype=np.int64)
        if resolve is None or ids.size == 0:
            return ids
        uniq = np.unique(ids)
        lut = {int(u): resolve(int(u)) for u in uniq}
        return np.fromiter((lut[int(i)] for i in ids), dtype=np.int64, count=ids.size)

    def _independent(self, a: _Candidate, cam: F64, frame: int) -> bool:
        if a.frame == frame:
            return False
        cfg = self.config
        base = float(np.linalg.norm(a.cam[:3, 3] - cam[:3, 3]))
        if base >= cfg.min_baseline_m:
            return True
        c = float(np.clip((np.trace(a.cam[:3, :3].T @ cam[:3, :3]) - 1) / 2, -1.0, 1.0))
        return math.degrees(math.acos(c)) >= cfg.min_angle_deg

    def observe(self, points: F64, instance_ids: I64, frame_index: int, T_world_cam: F64) -> int:
        """Offer one view's semantic surface points (``[N, 3]``, instance id per point). Returns new splats."""
        if not self.config.enabled:
            return 0
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ids = np.asarray(instance_ids, dtype=np.int64).reshape(-1)
        if ids.shape[0] != pts.shape[0]:
            raise SemanticsInputError("instance_ids", f"{ids.shape[0]} ids for {pts.shape[0]} points")
        if pts.shape[0] == 0:
            return 0
        keys = voxel_keys(pts, self.config.splat_voxel)
        # one representative point per (cell, instance) of this view: the first
        order = np.lexsort((ids, keys))
        k_sorted, i_sorted = keys[order], ids[order]
        first = np.ones(k_sorted.size, dtype=bool)
        first[1:] = (k_sorted[1:] != k_sorted[:-1]) | (i_sorted[1:] != i_sorted[:-1])
        sel = order[first]
        cam = np.asarray(T_world_cam, dtype=np.float64)
        view = self._views
        self._views += 1
        added = 0
        for j in sel.tolist():
            k = int(keys[j])
            if k in self._keys:
                continue
            iid = int(ids[j])
            c = self._cand.get(k)
            if c is None:
                self._cand[k] = _Candidate(iid, frame_index, cam, pts[j], view)
            elif c.instance != iid:
                self.conflicts += 1
                self._cand[k] = _Candidate(iid, frame_index, cam, pts[j], view)
            elif self._independent(c, cam, frame_index):
                self._keys[k] = len(self._inst)
                self._pos.append((c.point + pts[j]) / 2.0)
                self._inst.append(iid)
                del self._cand[k]
                added += 1
        n = self.config.uncontested_after
        if n is not None:  # one-view candidates no later view contradicted
            for k, c in list(self._cand.items()):
                if c.view <= view - n:
                    self._keys[k] = len(self._inst)
                    self._pos.append(c.point)
                    self._inst.append(c.instance)
                    del self._cand[k]
                    added += 1
        return added

    def points_of(self, instance_id: int, resolve: Callable[[int], int] | None = None) -> F64:
        """``[M, 3]`` splat positions of one (resolved) instance: the highlight set."""
        ids = self.instance_ids(resolve)
        return self.positions[ids == instance_id] if ids.size else np.zeros((0, 3))
