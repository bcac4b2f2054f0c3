"""Walkable floor on a lattice: the cells that keep a clearance from every obstacle footprint and from
the map's edge, and their connected regions. The scene generator keeps its layouts walkable with it
and puts the robot on it; the case generator draws navigation goals from the robot's region. The
clearances are the corpus's own, chosen above what the tools' planner needs (robot radius 0.30 m
plus half a 5 cm cell), so a point the corpus calls reachable is reachable for the planner
(``tests/eval_corpus`` checks that with the planner itself)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

WALK_CLEARANCE_M = 0.45
CELL_M = 0.1

Rect = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max of a footprint, metres
BoolGrid = npt.NDArray[np.bool_]
FloatGrid = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FloorGrid:
    """Cell centres ``xs`` [nx], ``ys`` [ny] (map frame) and each cell's clearance [ny, nx], metres."""

    xs: FloatGrid
    ys: FloatGrid
    clearance: FloatGrid

    @classmethod
    def of(cls, rects: list[Rect], lo: tuple[float, float], hi: tuple[float, float]) -> FloorGrid:
        xs = np.arange(lo[0] + CELL_M / 2, hi[0], CELL_M, dtype=np.float64)
        ys = np.arange(lo[1] + CELL_M / 2, hi[1], CELL_M, dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys)
        clear = np.minimum(np.minimum(gx - lo[0], hi[0] - gx), np.minimum(gy - lo[1], hi[1] - gy))
        for x0, y0, x1, y1 in rects:
            dx = np.maximum(np.maximum(x0 - gx, gx - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - gy, gy - y1), 0.0)
            clear = np.minimum(clear, np.hypot(dx, dy))
        return cls(xs, ys, clear)

    def regions(self, clearance: float) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int64]]:
        """4-connected regions of the cells keeping ``clearance``: labels [ny, nx] (0 = not free) and
        the size of each region (index 0 is region 1)."""
        labels, _n = ndimage.label(self.clearance >= clearance)
        return np.asarray(labels, dtype=np.int32), np.bincount(labels.ravel())[1:]

    def distances(self, x: float, y: float) -> FloatGrid:
        gx, gy = np.meshgrid(self.xs, self.ys)
        return np.asarray(np.hypot(gx - x, gy - y), dtype=np.float64)

    def region_near(self, clearance: float, x: float, y: float, within: float) -> BoolGrid | None:
        """The region of the free cell nearest (x, y), if one lies within ``within`` metres."""
        labels, _sizes = self.regions(clearance)
        dist = np.where(labels > 0, self.distances(x, y), np.inf)
        k = int(np.argmin(dist))
        if not np.isfinite(dist.flat[k]) or dist.flat[k] > within:
            return None
        return np.asarray(labels == labels.flat[k])

    def contains(self, region: BoolGrid, x: float, y: float) -> bool:
        c = int(np.floor((x - self.xs[0] + CELL_M / 2) / CELL_M))
        r = int(np.floor((y - self.ys[0] + CELL_M / 2) / CELL_M))
        return 0 <= r < region.shape[0] and 0 <= c < region.shape[1] and bool(region[r, c])
