"""The TSDF mesh under the host's Gaussians: the ``mesh`` artefact (binary PLY with vertex colours, as
``mapper._artifacts.mesh_ply`` writes it) parsed into arrays, and a z-buffer triangle rasterizer in numba
with perspective-correct colour. ``rasterize_mesh_reference`` is its slow per-pixel reference.

Rules shared by both: pixel centres at integer coordinates (the Gaussians' convention), a pixel is covered
when its barycentric weights are all >= 0 (edges shared by two triangles may be drawn by either), triangles
with a vertex at or behind the near plane are dropped (no clipping: the operator's eye is never inside a
wall for long), the nearest depth wins.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict

from .._errors import BadRequestError

NEAR = 0.05
_VERTEX = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
_FACE = np.dtype([("n", "u1"), ("i", "<i4", 3)])


class MeshArrays(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    vertices: np.ndarray  # [V, 3] float32, map frame
    colors: np.ndarray  # [V, 3] float32 in [0, 1]
    triangles: np.ndarray  # [T, 3] int64


def parse_mesh_ply(data: bytes) -> MeshArrays:
    """The mapper's binary mesh PLY; anything else raises ``BadRequestError`` naming the part."""
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise BadRequestError("the mesh artefact is not a PLY file", field="mesh")
    head = data[:end].decode("ascii", "replace").splitlines()
    counts = {p[1]: int(p[2]) for p in (line.split() for line in head) if len(p) == 3 and p[0] == "element"}
    if "binary_little_endian" not in head[1] or set(counts) != {"vertex", "face"}:
        raise BadRequestError("the mesh artefact is not the mapper's binary vertex/face PLY", field="mesh")
    body = memoryview(data)[end + len(b"end_header\n") :]
    nv, nf = counts["vertex"], counts["face"]
    if len(body) != nv * _VERTEX.itemsize + nf * _FACE.itemsize:
        raise BadRequestError("the mesh artefact's size does not match its header", field="mesh")
    vert = np.frombuffer(body, _VERTEX, nv)
    face = np.frombuffer(body, _FACE, nf, offset=nv * _VERTEX.itemsize)
    tri = face["i"].astype(np.int64)
    if (face["n"] != 3).any() or (nf and (tri.min() < 0 or tri.max() >= nv)):
        raise BadRequestError(
            "the mesh artefact has a face that is not a triangle of its vertices", field="mesh"
        )
    return MeshArrays(
        vertices=np.ascontiguousarray(vert["p"], np.float32),
        colors=np.ascontiguousarray(vert["c"], np.float32) / 255.0,
        triangles=np.ascontiguousarray(tri),
    )


def cluster_mesh(mesh: MeshArrays, cell: float) -> MeshArrays:
    """The mesh at a level of detail for an eye: vertex clustering on a grid of ``cell`` metres (each
    occupied cell's vertices become one, at their mean position with their mean colour), triangles
    re-indexed, those that collapsed (two corners in one cell) or repeat another's corners dropped; the
    kept triangles keep their order and winding. ``cell`` at most the TSDF voxel changes nothing a
    triangle spans; coarser, an eye's raster draws fewer, larger triangles (``StereoSettings.mesh_cell_m``)."""
    if not (math.isfinite(cell) and cell > 0):
        raise BadRequestError(f"cell: must be a finite length > 0, got {cell}", field="cell")
    v = mesh.vertices.astype(np.float64)
    if len(v) == 0:
        return mesh
    q = np.floor(v / cell).astype(np.int64)
    q -= q.min(axis=0)
    dims = q.max(axis=0) + 1
    key = (q[:, 2] * dims[1] + q[:, 1]) * dims[0] + q[:, 0]
    _, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    n = int(inv.max()) + 1
    count = np.bincount(inv, minlength=n).astype(np.float64)[:, None]
    pos = np.stack([np.bincount(inv, v[:, k], n) for k in range(3)], 1) / count
    col = np.stack([np.bincount(inv, mesh.colors[:, k], n) for k in range(3)], 1) / count
    tri = inv[mesh.triangles]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    corners = np.sort(tri, axis=1)
    _, first = np.unique(corners, axis=0, return_index=True)
    return MeshArrays(
        vertices=pos.astype(np.float32),
        colors=col.astype(np.float32),
        triangles=np.ascontiguousarray(tri[np.sort(first)]),
    )


def _camera_space(
    vertices: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex (u, v) pixel and camera z (``K`` = fx, fy, cx, cy)."""
    pc = vertices.astype(np.float64) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[:, 2]
    zs = np.where(z > NEAR, z, 1.0)
    uv = np.stack([K[0] * pc[:, 0] / zs + K[2], K[1] * pc[:, 1] / zs + K[3]], 1)
    return uv, z


@numba.njit(nogil=True, cache=True)
def _raster(
    tri: np.ndarray,
    uv: np.ndarray,
    z: np.ndarray,
    col: np.ndarray,
    W: int,
    H: int,
    zbuf: np.ndarray,
    out: np.ndarray,
) -> None:
    r0, r1 = 0, H - 1
    for t in range(tri.shape[0]):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        z0, z1, z2 = z[i0], z[i1], z[i2]
        if z0 <= NEAR or z1 <= NEAR or z2 <= NEAR:
            continue
        x0, y0, x1, y1, x2, y2 = uv[i0, 0], uv[i0, 1], uv[i1, 0], uv[i1, 1], uv[i2, 0], uv[i2, 1]
        ymin = max(r0, math.ceil(min(y0, min(y1, y2))))
        ymax = min(r1, math.floor(max(y0, max(y1, y2))))
        if ymin > ymax:
            continue
        xmin = max(0, math.ceil(min(x0, min(x1, x2))))
        xmax = min(W - 1, math.floor(max(x0, max(x1, x2))))
        if xmin > xmax:
            continue
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        iz0, iz1, iz2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
        for py in range(ymin, ymax + 1):
            for px in range(xmin, xmax + 1):
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0 or w1 < 0 or w2 < 0:
                    continue
                iz = w0 * iz0 + w1 * iz1 + w2 * iz2
                depth = 1.0 / iz
                if depth >= zbuf[py, px]:
                    continue
                zbuf[py, px] = depth
                a0, a1, a2 = w0 * iz0 / iz, w1 * iz1 / iz, w2 * iz2 / iz
                for c in range(3):
                    out[py, px, c] = a0 * col[i0, c] + a1 * col[i1, c] + a2 * col[i2, c]


def rasterize_mesh(
    mesh: MeshArrays,
    T_cam_world: np.ndarray,
    K: np.ndarray,
    W: int,
    H: int,
    background: np.ndarray,
    between: Callable[[], None] | None = None,
    chunk: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(colour [H, W, 3] float32 over ``background``, depth [H, W] float64, inf where no triangle).

    ``chunk``: the vertices are projected and the triangles drawn in slices of at most this many, in
    order, with ``between()`` called before each (a caller that must step aside for other work waits
    there; the image is the same: the slices go through one z-buffer in the triangles' order)."""
    if chunk is not None and chunk < 1:
        raise BadRequestError(f"chunk: must be >= 1, got {chunk}", field="chunk")
    nv, nt = len(mesh.vertices), len(mesh.triangles)
    step_v, step_t = (max(nv, 1), max(nt, 1)) if chunk is None else (chunk, chunk)
    uv, z = np.empty((nv, 2)), np.empty(nv)
    for a in range(0, nv, step_v):
        if between is not None:
            between()
        uv[a : a + step_v], z[a : a + step_v] = _camera_space(mesh.vertices[a : a + step_v], T_cam_world, K)
    zbuf = np.full((H, W), np.inf)
    out = np.array(background, np.float32, copy=True)
    for a in range(0, nt, step_t):
        if between is not None:
            between()
        _raster(mesh.triangles[a : a + step_t], uv, z, mesh.colors, W, H, zbuf, out)  # serial, GIL-free
    return out, zbuf


def rasterize_mesh_reference(
    mesh: MeshArrays, T_cam_world: np.ndarray, K: np.ndarray, W: int, H: int, background: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slow reference: every pixel against every triangle in Python."""
    uv, z = _camera_space(mesh.vertices, T_cam_world, K)
    zbuf = np.full((H, W), np.inf)
    out = np.array(background, np.float32, copy=True)
    for py in range(H):
        for px in range(W):
            for i0, i1, i2 in mesh.triangles.tolist():
                if min(z[i0], z[i1], z[i2]) <= NEAR:
                    continue
                (x0, y0), (x1, y1), (x2, y2) = uv[i0], uv[i1], uv[i2]
                area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
                if abs(area) < 1e-12:
                    continue
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / area
                w2 = 1.0 - w0 - w1
                if min(w0, w1, w2) < 0:
                    continue
                iz = w0 / z[i0] + w1 / z[i1] + w2 / z[i2]
                if 1.0 / iz >= zbuf[py, px]:
                    continue
                zbuf[py, px] = 1.0 / iz
                a = np.array([w0 / z[i0], w1 / z[i1], w2 / z[i2]]) / iz
                out[py, px] = a @ mesh.colors[[i0, i1, i2]]
    return out, zbuf
