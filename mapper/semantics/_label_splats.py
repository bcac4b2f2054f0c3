"""Label Splats: frozen, semantic-only points on the reconstructed surface.

A semantic pixel (inside a detection assigned to instance ``i``) is lifted through the *surface*
depth: the TSDF raycast depth when the mapper supplies it, so the point lies on the SDF zero
crossing, or the sensor depth otherwise. Its ``splat_voxel`` cell becomes a candidate; when a second,
independent view (a different frame whose camera moved at least ``min_baseline_m`` or turned
``min_angle_deg``) puts a point of the same instance in the same cell, a Label Splat is created there
at the mean of the two surface points. A view of another instance resets the candidate.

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


class _Candidate:
    __slots__ = ("cam", "frame", "instance", "point")

    def __init__(self, instance: int, frame: int, cam: F64, point: F64) -> None:
        self.instance, self.frame, self.cam, self.point = instance, frame, cam, point


class LabelSplats:
    """The Label Splat layer (append-only except for instance id remapping)."""

    def __init__(self, config: LabelSplatConfig | None = None) -> None:
        self.config = config or LabelSplatConfig()
        self._keys: dict[int, int] = {}  # cell key -> splat index
        self._pos: list[F64] = []
        self._inst: list[int] = []
        self._cand: dict[int, _Candidate] = {}
        self.conflicts = 0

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
        added = 0
        for j in sel.tolist():
            k = int(keys[j])
            if k in self._keys:
                continue
            iid = int(ids[j])
            c = self._cand.get(k)
            if c is None:
                self._cand[k] = _Candidate(iid, frame_index, cam, pts[j])
            elif c.instance != iid:
                self.conflicts += 1
                self._cand[k] = _Candidate(iid, frame_index, cam, pts[j])
            elif self._independent(c, cam, frame_index):
                self._keys[k] = len(self._inst)
                self._pos.append((c.point + pts[j]) / 2.0)
                self._inst.append(iid)
                del self._cand[k]
                added += 1
        return added

    def points_of(self, instance_id: int, resolve: Callable[[int], int] | None = None) -> F64:
        """``[M, 3]`` splat positions of one (resolved) instance: the highlight set."""
        ids = self.instance_ids(resolve)
        return self.positions[ids == instance_id] if ids.size else np.zeros((0, 3))
