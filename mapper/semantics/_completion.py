"""Surface completion: the map's fused surface that no segmented view labelled, given to the object it
belongs to.

Segmentation runs at 2 Hz, the mapper fuses every frame: on the synthetic orbit (240 frames, 16
segmentations) 70% of the object surface left unlabelled by Label Splats had been fused from frames no
segmented view covered (a sofa's side seen between two segmentations). A fused surface point is given to
an object when (1) no Label Splat lies within one splat cell of it (it is not labelled yet), (2) its
nearest Label Splat within ``reach`` belongs to that object (no other object's labels are nearer), and
(3) it lies inside the object's box (fitted to its Label Splats) grown by ``margin``. One point per splat
cell is kept. Completed points are labels, not geometry: the object's box and centroid still come from
its Label Splats alone (no feedback), its coverage and the evaluation's label transfer count both.

``complete_surfaces_reference`` is the per-point loop the vectorised ``complete_surfaces`` is tested
against.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from scene_model import OBB

from ._lift import voxel_keys

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class CompletionConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(default=True, description="complete objects' surfaces at finish()")
    margin: float = Field(
        default=0.0,
        ge=0,
        description="the object's box is grown by this much, metres (2 cm: 23% of the completed points off the "
        "object, mostly floor around its foot; 0: 13%)",
    )
    reach: float = Field(
        default=0.3, gt=0, description="a surface point's nearest Label Splat must be within this, metres"
    )


def _inside(points: F64, box: OBB, margin: float) -> npt.NDArray[np.bool_]:
    R = np.asarray(box.rotation, np.float64)  # R_map_box
    local = (points - np.asarray(box.center, np.float64)) @ R  # = R^T (p - c) per row
    half = np.asarray(box.extent, np.float64) / 2 + margin
    out: npt.NDArray[np.bool_] = np.all(np.abs(local) <= half, axis=1)
    return out


def complete_surfaces(
    surface: F64,
    splat_positions: F64,
    splat_ids: I64,
    boxes: Mapping[int, OBB],
    cell: float,
    config: CompletionConfig | None = None,
) -> tuple[F64, I64]:
    """Completed points ``[M, 3]`` and their instance ids ``[M]`` (``surface``: the fused surface points
    ``[N, 3]``; ``splat_ids``: each splat's resolved instance id; ``boxes``: per published instance)."""
    from scipy.spatial import cKDTree

    cfg = config or CompletionConfig()
    empty = (np.zeros((0, 3), np.float64), np.zeros(0, np.int64))
    s = np.asarray(surface, np.float64).reshape(-1, 3)
    if s.shape[0] == 0 or len(splat_positions) == 0 or not boxes:
        return empty
    d, j = cKDTree(splat_positions).query(s, k=1, distance_upper_bound=cfg.reach)
    ok = np.isfinite(d) & (d > cell)
    idx = np.flatnonzero(ok)
    owner = np.asarray(splat_ids, np.int64)[j[idx]]
    keep = np.zeros(idx.size, bool)
    for iid, box in boxes.items():
        m = owner == iid
        if m.any():
            keep[m] = _inside(s[idx[m]], box, cfg.margin)
    idx, owner = idx[keep], owner[keep]
    if idx.size == 0:
        return empty
    _, first = np.unique(voxel_keys(s[idx], cell), return_index=True)
    first.sort()
    return s[idx[first]], owner[first]


def complete_surfaces_reference(
    surface: F64,
    splat_positions: F64,
    splat_ids: I64,
    boxes: Mapping[int, OBB],
    cell: float,
    config: CompletionConfig | None = None,
) -> tuple[F64, I64]:
    """Slow oracle: the same rule point by point (brute-force nearest splat)."""
    cfg = config or CompletionConfig()
    pts: list[F64] = []
    ids: list[int] = []
    cells: set[int] = set()
    sp = np.asarray(splat_positions, np.float64)
    for p in np.asarray(surface, np.float64).reshape(-1, 3):
        if sp.shape[0] == 0:
            break
        dist = np.linalg.norm(sp - p, axis=1)
        k = int(np.argmin(dist))
        if not (cell < dist[k] <= cfg.reach):
            continue
        iid = int(splat_ids[k])
        box = boxes.get(iid)
        if box is None or not bool(_inside(p[None], box, cfg.margin)[0]):
            continue
        key = int(voxel_keys(p[None], cell)[0])
        if key in cells:
            continue
        cells.add(key)
        pts.append(p)
        ids.append(iid)
    if not pts:
        return np.zeros((0, 3), np.float64), np.zeros(0, np.int64)
    return np.asarray(pts, np.float64), np.asarray(ids, np.int64)
