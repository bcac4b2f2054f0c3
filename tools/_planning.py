"""Collision-free goals: a 2D occupancy grid from the Scene Model and an A* planner on it.

The grid covers the map's footprint (``SceneBounds``) at ``PlannerConfig.resolution_m``. A cell is
*blocked* when its centre is closer than ``inflation`` to an obstacle footprint (a box that starts
at most ``SafetyConfig.obstacle_max_bottom_m`` above the floor: furniture and walls) or to the map edge, where

    inflation = robot radius + half a cell diagonal.

The half diagonal makes the grid conservative: any point of a segment between two 8-adjacent free
cell centres is within half a diagonal of one of them, so a path through free centres keeps at least
the robot radius from every footprint (the continuous test ``segment_clear`` checks exactly that,
and the smoothed path is made only of segments it accepts).

``plan_path`` runs A* (8-connected, no corner cutting, octile heuristic) from the robot to a goal,
then shortens the cell path by line-of-sight ("string pulling") under ``segment_clear``.
``blocked_reference`` and ``components_reference`` are the slow per-cell references of the numpy
grid and the scipy connected-component labelling.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import weakref
from collections import deque
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from scene_model import AABB

from ._boxes import footprint_distance
from ._config import PlannerConfig, ToolConfig
from ._errors import NoPathError
from ._safety import obstacles
from ._types import Pose2D
from ._view import SceneView

BoolGrid = npt.NDArray[np.bool_]
IntGrid = npt.NDArray[np.int32]
Cell = tuple[int, int]  # (row = y index, col = x index)
_SQRT2 = math.sqrt(2.0)
_EPS = 1e-9


@dataclass(frozen=True)
class Footprint:
    """An obstacle's xy footprint (the continuous geometry the grid is built from)."""

    object_id: int
    label: str
    min_x: float
    min_y: float
    max_x: float
    max_y: float

    @property
    def aabb(self) -> AABB:
        return AABB(min=(self.min_x, self.min_y, 0.0), max=(self.max_x, self.max_y, 0.0))


@dataclass(frozen=True)
class PlannedPath:
    """A collision-free polyline from the robot to the goal (map frame, metres)."""

    points: tuple[tuple[float, float], ...]
    length_m: float
    cells_expanded: int
    escaped: bool = False  # the first segment leaves the inflation around the start


@dataclass
class OccupancyGrid:
    """Blocked cells of the map's footprint, plus the continuous obstacles they were built from."""

    origin_x: float
    origin_y: float
    resolution: float
    blocked: BoolGrid  # shape (ny, nx)
    footprints: tuple[Footprint, ...]
    bounds: tuple[float, float, float, float]  # min_x, min_y, max_x, max_y
    radius: float
    inflation: float
    version: int
    _labels: IntGrid | None = field(default=None, repr=False)
    _graph: Any = field(default=None, repr=False)
    _sssp: dict[Cell, tuple[npt.NDArray[np.float64], npt.NDArray[np.int32]]] = field(
        default_factory=dict, repr=False
    )
    _fp: npt.NDArray[np.float64] | None = field(default=None, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        ny, nx = self.blocked.shape
        return int(ny), int(nx)

    def cell(self, x: float, y: float) -> Cell:
        ny, nx = self.shape
        c = min(nx - 1, max(0, math.floor((x - self.origin_x) / self.resolution)))
        r = min(ny - 1, max(0, math.floor((y - self.origin_y) / self.resolution)))
        return r, c

    def center(self, cell: Cell) -> tuple[float, float]:
        r, c = cell
        return self.origin_x + (c + 0.5) * self.resolution, self.origin_y + (r + 0.5) * self.resolution

    def is_free(self, cell: Cell) -> bool:
        return not bool(self.blocked[cell])

    @property
    def labels(self) -> IntGrid:
        """Connected components of the free cells under the planner's moves (8-connected, no corner
        cutting; 0 = blocked, 1.. = components)."""
        if self._labels is None:
            _n, lab = connected_components(self.graph(), directed=False)
            out = np.asarray(lab, dtype=np.int32).reshape(self.shape) + 1
            out[self.blocked] = 0
            self._labels = out
        return self._labels

    # -- continuous checks ----------------------------------------------------------------------
    def point_clearance(self, x: float, y: float) -> tuple[float, Footprint | None]:
        """Distance from (x, y) to the nearest footprint or map edge, and that footprint (None: edge)."""
        bx0, by0, bx1, by1 = self.bounds
        best: float = min(x - bx0, bx1 - x, y - by0, by1 - y)
        hit: Footprint | None = None
        for f in self.footprints:
            d = footprint_distance(f.aabb, x, y)
            if d < best:
                best, hit = d, f
        return best, hit

    def segment_clear(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """True when the whole segment keeps at least the robot radius from every footprint and edge
        (``segment_blocker`` on the footprints whose box, grown by the radius, meets the segment's)."""
        if self._fp is None:
            self._fp = np.array(
                [(f.min_x, f.min_y, f.max_x, f.max_y) for f in self.footprints], dtype=np.float64
            ).reshape(-1, 4)
        r = self.radius
        fp = self._fp
        near = (
            (fp[:, 0] - r <= max(a[0], b[0]))
            & (fp[:, 2] + r >= min(a[0], b[0]))
            & (fp[:, 1] - r <= max(a[1], b[1]))
            & (fp[:, 3] + r >= min(a[1], b[1]))
        )
        cands = [self.footprints[i] for i in np.flatnonzero(near)]
        return segment_blocker(a, b, cands, self.bounds, r) is None

    def graph(self) -> Any:
        """The free cells as a sparse 8-connected graph (no corner cutting), cached."""
        if self._graph is None:
            self._graph = _grid_graph(self.blocked)
        return self._graph

    def distances_from(self, start: Cell) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32]]:
        """Dijkstra (scipy) from ``start`` over the free cells: (cost in cells, predecessor) per cell."""
        got = self._sssp.get(start)
        if got is None:
            _ny, nx = self.shape
            dist, pred = dijkstra(
                self.graph(), directed=True, indices=start[0] * nx + start[1], return_predecessors=True
            )
            got = (np.asarray(dist, dtype=np.float64), np.asarray(pred, dtype=np.int32))
            if len(self._sssp) >= 8:
                self._sssp.pop(next(iter(self._sssp)))
            self._sssp[start] = got
        return got


def segment_rect_distance(a: tuple[float, float], b: tuple[float, float], f: Footprint) -> float:
    """Exact distance between segment ab and the rectangle ``f`` (0 when they intersect)."""
    if _segment_hits_rect(a, b, f):
        return 0.0
    d = min(footprint_distance(f.aabb, a[0], a[1]), footprint_distance(f.aabb, b[0], b[1]))
    for cx, cy in ((f.min_x, f.min_y), (f.min_x, f.max_y), (f.max_x, f.min_y), (f.max_x, f.max_y)):
        d = min(d, _point_segment_distance(cx, cy, a, b))
    return d


def segment_blocker(
    a: tuple[float, float],
    b: tuple[float, float],
    footprints: tuple[Footprint, ...] | list[Footprint],
    bounds: tuple[float, float, float, float],
    radius: float,
) -> Footprint | str | None:
    """The first footprint the segment passes within ``radius`` of, ``"edge"`` for the map edge, or None."""
    bx0, by0, bx1, by1 = bounds
    for x, y in (a, b):  # the shrunk bounds are convex: the endpoints decide
        if (
            x < bx0 + radius - _EPS
            or x > bx1 - radius + _EPS
            or y < by0 + radius - _EPS
            or y > by1 - radius + _EPS
        ):
            return "edge"
    for f in footprints:
        if segment_rect_distance(a, b, f) < radius - _EPS:
            return f
    return None


def _point_segment_distance(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 <= 0 else max(0.0, min(1.0, ((px - a[0]) * dx + (py - a[1]) * dy) / L2))
    return math.hypot(px - (a[0] + t * dx), py - (a[1] + t * dy))


def _segment_hits_rect(a: tuple[float, float], b: tuple[float, float], f: Footprint) -> bool:
    """Liang-Barsky clipping of segment ab against the closed rectangle."""
    t0, t1 = 0.0, 1.0
    dx, dy = b[0] - a[0], b[1] - a[1]
    for p, q in (
        (-dx, a[0] - f.min_x),
        (dx, f.max_x - a[0]),
        (-dy, a[1] - f.min_y),
        (dy, f.max_y - a[1]),
    ):
        if abs(p) < 1e-15:
            if q < 0:
                return False
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 > t1:
            return False
    return True


# -- building the grid --------------------------------------------------------------------------
def footprints_of(view: SceneView, config: ToolConfig) -> tuple[Footprint, ...]:
    return tuple(
        Footprint(o.id, o.label, o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])
        for o in obstacles(view.scene, config.safety)
    )


def _grid_geometry(view: SceneView, config: ToolConfig) -> tuple[float, float, int, int, float, float]:
    b = view.scene.bounds.aabb
    res = config.planner.resolution_m
    nx = max(1, math.ceil((b.max[0] - b.min[0]) / res))
    ny = max(1, math.ceil((b.max[1] - b.min[1]) / res))
    if nx * ny > config.planner.max_cells:
        raise NoPathError(
            f"the map ({b.max[0] - b.min[0]:.1f} x {b.max[1] - b.min[1]:.1f} m) needs {nx * ny} grid cells "
            f"at {res} m, more than planner.max_cells={config.planner.max_cells}"
        )
    r = config.safety.robot_radius_m
    return b.min[0], b.min[1], nx, ny, r, r + res * _SQRT2 / 2


def build_grid(view: SceneView, config: ToolConfig) -> OccupancyGrid:
    """The occupancy grid of ``view`` (numpy; ``blocked_reference`` is the per-cell reference)."""
    x0, y0, nx, ny, r, infl = _grid_geometry(view, config)
    res = config.planner.resolution_m
    b = view.scene.bounds.aabb
    xs = x0 + (np.arange(nx) + 0.5) * res
    ys = y0 + (np.arange(ny) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)  # (ny, nx)
    blocked = (X < b.min[0] + infl) | (X > b.max[0] - infl) | (Y < b.min[1] + infl) | (Y > b.max[1] - infl)
    fps = footprints_of(view, config)
    for f in fps:
        # rows/cols that can be within the inflation: touch only that window
        c0 = max(0, math.floor((f.min_x - infl - x0) / res))
        c1 = min(nx, math.ceil((f.max_x + infl - x0) / res) + 1)
        r0 = max(0, math.floor((f.min_y - infl - y0) / res))
        r1 = min(ny, math.ceil((f.max_y + infl - y0) / res) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        wx, wy = X[r0:r1, c0:c1], Y[r0:r1, c0:c1]
        dx = np.maximum(0.0, np.maximum(f.min_x - wx, wx - f.max_x))
        dy = np.maximum(0.0, np.maximum(f.min_y - wy, wy - f.max_y))
        blocked[r0:r1, c0:c1] |= dx * dx + dy * dy < infl * infl
    return OccupancyGrid(
        origin_x=x0,
        origin_y=y0,
        resolution=res,
        blocked=blocked,
        footprints=fps,
        bounds=(b.min[0], b.min[1], b.max[0], b.max[1]),
        radius=r,
        inflation=infl,
        version=view.version,
    )


def blocked_reference(view: SceneView, config: ToolConfig) -> BoolGrid:
    """Slow per-cell reference of ``build_grid(...).blocked``."""
    x0, y0, nx, ny, _r, infl = _grid_geometry(view, config)
    res = config.planner.resolution_m
    b = view.scene.bounds.aabb
    fps = footprints_of(view, config)
    out = np.zeros((ny, nx), dtype=bool)
    for row in range(ny):
        for col in range(nx):
            x, y = x0 + (col + 0.5) * res, y0 + (row + 0.5) * res
            edge = min(x - b.min[0], b.max[0] - x, y - b.min[1], b.max[1] - y)
            near = any(footprint_distance(f.aabb, x, y) < infl for f in fps)
            out[row, col] = edge < infl or near
    return out


def components_reference(blocked: BoolGrid) -> IntGrid:
    """Slow flood-fill reference of ``OccupancyGrid.labels`` (same partition, labels in scan order)."""
    ny, nx = blocked.shape
    out = np.zeros((ny, nx), dtype=np.int32)
    n = 0
    for r in range(ny):
        for c in range(nx):
            if blocked[r, c] or out[r, c]:
                continue
            n += 1
            out[r, c] = n
            q = deque([(r, c)])
            while q:
                cr, cc = q.popleft()
                for dr in (-1, 0, 1):
                    for dc in (-1, 0, 1):
                        rr, c2 = cr + dr, cc + dc
                        if not (0 <= rr < ny and 0 <= c2 < nx) or blocked[rr, c2] or out[rr, c2]:
                            continue
                        if dr and dc and (blocked[cr + dr, cc] or blocked[cr, cc + dc]):
                            continue  # the planner's moves: no corner cutting
                        out[rr, c2] = n
                        q.append((rr, c2))
    return out


_CACHE: weakref.WeakKeyDictionary[SceneView, dict[tuple[float, float, float], OccupancyGrid]] = (
    weakref.WeakKeyDictionary()
)
_CACHE_LOCK = threading.Lock()


def grid_for(view: SceneView, config: ToolConfig) -> OccupancyGrid:
    """``build_grid`` cached per scene version (views are built once per version)."""
    key = (config.planner.resolution_m, config.safety.robot_radius_m, config.safety.obstacle_max_bottom_m)
    with _CACHE_LOCK:
        per = _CACHE.get(view)
        if per is not None and key in per:
            return per[key]
    grid = build_grid(view, config)
    with _CACHE_LOCK:
        _CACHE.setdefault(view, {})[key] = grid
    return grid


# -- planning ------------------------------------------------------------------------------------
_NEIGHBOURS: tuple[tuple[int, int, float], ...] = (
    (0, 1, 1.0),
    (1, 0, 1.0),
    (0, -1, 1.0),
    (-1, 0, 1.0),
    (1, 1, _SQRT2),
    (1, -1, _SQRT2),
    (-1, 1, _SQRT2),
    (-1, -1, _SQRT2),
)


def _grid_graph(blocked: BoolGrid) -> Any:
    ny, nx = blocked.shape
    free = ~blocked
    idx = np.arange(ny * nx, dtype=np.int64).reshape(ny, nx)
    rows: list[npt.NDArray[np.int64]] = []
    cols: list[npt.NDArray[np.int64]] = []
    wts: list[npt.NDArray[np.float64]] = []
    for dr, dc, w in _NEIGHBOURS:
        r0, r1 = max(0, -dr), ny - max(0, dr)
        c0, c1 = max(0, -dc), nx - max(0, dc)
        if r0 >= r1 or c0 >= c1:
            continue
        ok = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:  # no corner cutting
            ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
        src = idx[r0:r1, c0:c1][ok]
        dst = idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok]
        rows.append(src)
        cols.append(dst)
        wts.append(np.full(src.shape, w))
    n = ny * nx
    return coo_matrix(
        (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()


def shortest_cells(grid: OccupancyGrid, start: Cell, goal: Cell) -> tuple[list[Cell], int] | None:
    """The fast path of ``astar``: a shortest 8-connected cell path by scipy's Dijkstra (cached per
    start cell, so the standoff candidates and legs of one request share one search)."""
    if grid.blocked[start] or grid.blocked[goal]:
        return None
    dist, pred = grid.distances_from(start)
    _ny, nx = grid.shape
    g = goal[0] * nx + goal[1]
    if not math.isfinite(float(dist[g])):
        return None
    out = [goal]
    cur = g
    s = start[0] * nx + start[1]
    while cur != s:
        cur = int(pred[cur])
        if cur < 0:
            return None
        out.append((cur // nx, cur % nx))
    return out[::-1], int(np.isfinite(dist).sum())


def _octile(a: Cell, b: Cell) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (_SQRT2 - 1.0) * min(dr, dc)


def astar(grid: OccupancyGrid, start: Cell, goal: Cell, max_expansions: int) -> tuple[list[Cell], int] | None:
    """Shortest 8-connected path of free cells (no corner cutting), or None; also the expansions."""
    blocked = grid.blocked
    ny, nx = grid.shape
    if blocked[start] or blocked[goal]:
        return None
    g: dict[Cell, float] = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    heap: list[tuple[float, float, Cell]] = [(_octile(start, goal), 0.0, start)]
    closed: set[Cell] = set()
    expanded = 0
    while heap:
        _f, gc, cur = heapq.heappop(heap)
        if cur in closed:
            continue
        if cur == goal:
            path = [cur]
            while cur in parent:
                cur = parent[cur]
                path.append(cur)
            return path[::-1], expanded
        closed.add(cur)
        expanded += 1
        if expanded > max_expansions:
            return None
        r, c = cur
        for dr, dc, w in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < ny and 0 <= cc < nx) or blocked[rr, cc]:
                continue
            if dr and dc and (blocked[r + dr, c] or blocked[r, c + dc]):
                continue  # no corner cutting
            nb = (rr, cc)
            ng = gc + w
            if ng < g.get(nb, math.inf) - 1e-12:
                g[nb] = ng
                parent[nb] = cur
                heapq.heappush(heap, (ng + _octile(nb, goal), ng, nb))
    return None


def start_cells(grid: OccupancyGrid, start: Pose2D, escape_m: float) -> tuple[dict[int, Cell], bool]:
    """The free cells a plan may start from, one per free component: the robot's own cell, or, when
    it stands in the inflation (``escaped``), the nearest free cell of every component within
    ``escape_m``. ``NoPathError`` when there is none."""
    cell = grid.cell(start.x, start.y)
    if grid.is_free(cell):
        return {int(grid.labels[cell]): cell}, False
    r0, c0 = cell
    k = max(1, math.ceil(escape_m / grid.resolution))
    ny, nx = grid.shape
    best: dict[int, tuple[float, Cell]] = {}
    lab = grid.labels
    for r in range(max(0, r0 - k), min(ny, r0 + k + 1)):
        for c in range(max(0, c0 - k), min(nx, c0 + k + 1)):
            label = int(lab[r, c])
            if label == 0:
                continue
            cx, cy = grid.center((r, c))
            d = math.hypot(cx - start.x, cy - start.y)
            if d <= escape_m and (label not in best or d < best[label][0]):
                best[label] = (d, (r, c))
    if not best:
        _, hit = grid.point_clearance(start.x, start.y)
        what = "the map edge" if hit is None else f"object {hit.object_id} ({hit.label})"
        raise NoPathError(
            f"the robot at ({start.x:.2f}, {start.y:.2f}) is boxed in by {what}: no free floor within {escape_m} m"
        )
    return {label: c for label, (_d, c) in best.items()}, True


def reachable(grid: OccupancyGrid, starts: dict[int, Cell], x: float, y: float) -> bool:
    """Whether a goal at (x, y) lies in a free component a start cell is in (its own cell, or a
    free cell next to it joined by a clear straight segment)."""
    return _goal_cell(grid, x, y, starts.keys()) is not None


def _goal_cell(grid: OccupancyGrid, x: float, y: float, labels: Collection[int]) -> tuple[int, Cell] | None:
    cell = grid.cell(x, y)
    lab = grid.labels
    own = int(lab[cell])
    if own in labels and own != 0:
        return own, cell
    # a goal exactly at the inflation edge: a neighbouring free cell joined by a clear segment
    r0, c0 = cell
    ny, nx = grid.shape
    best: tuple[float, int, Cell] | None = None
    for r in range(max(0, r0 - 2), min(ny, r0 + 3)):
        for c in range(max(0, c0 - 2), min(nx, c0 + 3)):
            label = int(lab[r, c])
            if label == 0 or label not in labels:
                continue
            ctr = grid.center((r, c))
            if grid.segment_clear(ctr, (x, y)):
                d = math.hypot(ctr[0] - x, ctr[1] - y)
                if best is None or d < best[0]:
                    best = (d, label, (r, c))
    return None if best is None else (best[1], best[2])


def plan_path(
    grid: OccupancyGrid, start: Pose2D, goal: tuple[float, float], config: PlannerConfig
) -> PlannedPath:
    """A collision-free polyline from ``start`` to ``goal``; ``NoPathError`` with the reason otherwise."""
    gx, gy = goal
    clear, hit = grid.point_clearance(gx, gy)
    if clear < grid.radius - _EPS:
        what = "the map edge" if hit is None else f"object {hit.object_id} ({hit.label})"
        raise NoPathError(f"the goal ({gx:.2f}, {gy:.2f}) is within the robot radius of {what}")
    starts, escaped = start_cells(grid, start, config.escape_m)
    found_goal = _goal_cell(grid, gx, gy, starts.keys())
    if found_goal is None:
        raise NoPathError(
            f"no collision-free path from the robot at ({start.x:.2f}, {start.y:.2f}) to ({gx:.2f}, {gy:.2f}): "
            "the goal is not on the floor the robot can reach"
        )
    label, g_cell = found_goal
    found = shortest_cells(grid, starts[label], g_cell)
    if found is None:
        raise NoPathError(
            f"the planner gave up after {config.max_expansions} cells between ({start.x:.2f}, {start.y:.2f}) "
            f"and ({gx:.2f}, {gy:.2f})"
        )
    cells, expanded = found
    pts: list[tuple[float, float]] = [(start.x, start.y)]
    pts += [grid.center(c) for c in cells]
    pts.append((gx, gy))
    smooth = _shortcut(grid, pts, keep_first=escaped)
    length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(smooth))
    return PlannedPath(points=tuple(smooth), length_m=length, cells_expanded=expanded, escaped=escaped)


def _shortcut(
    grid: OccupancyGrid, pts: list[tuple[float, float]], keep_first: bool
) -> list[tuple[float, float]]:
    """Greedy line-of-sight shortening: from each kept point, go on while the next point is still
    in clear sight (one segment test per point)."""
    # drop duplicates (start or goal inside their own cell centre)
    dedup = [pts[0]]
    for p in pts[1:]:
        if math.hypot(p[0] - dedup[-1][0], p[1] - dedup[-1][1]) > 1e-9:
            dedup.append(p)
    pts = dedup
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    i = 0
    if keep_first:  # the escape segment leaves the inflation: keep it as it is
        out.append(pts[1])
        i = 1
    n = len(pts)
    while i < n - 1:
        j = i + 1
        while j + 1 < n and grid.segment_clear(pts[i], pts[j + 1]):
            j += 1
        out.append(pts[j])
        i = j
    return out


def path_collisions(
    points: list[tuple[float, float]] | tuple[tuple[float, float], ...],
    footprints: tuple[Footprint, ...] | list[Footprint],
    bounds: tuple[float, float, float, float],
    radius: float,
    *,
    skip_first: bool = False,
) -> int:
    """How many segments of a polyline pass within ``radius`` of a footprint or the edge (0 = safe)."""
    n = 0
    for k, (a, b) in enumerate(itertools.pairwise(points)):
        if skip_first and k == 0:
            continue
        if segment_blocker(a, b, footprints, bounds, radius) is not None:
            n += 1
    return n


def pose_collisions(
    points: list[tuple[float, float]] | tuple[tuple[float, float], ...],
    footprints: tuple[Footprint, ...] | list[Footprint],
    bounds: tuple[float, float, float, float],
    radius: float,
) -> int:
    """How many sampled robot positions lie within ``radius`` of a footprint or the map edge (for
    reported pose trails, whose chords between samples may cut a corner the robot drove around)."""
    bx0, by0, bx1, by1 = bounds
    n = 0
    for x, y in points:
        edge = min(x - bx0, bx1 - x, y - by0, by1 - y)
        if edge < radius - _EPS or any(footprint_distance(f.aabb, x, y) < radius - _EPS for f in footprints):
            n += 1
    return n
