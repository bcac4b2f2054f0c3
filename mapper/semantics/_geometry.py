"""Object geometry from its semantic points: centroid, AABB, gravity-aligned OBB (PCA), coverage.

The OBB is PCA in the floor plane (yaw only: the Scene Model is z-up and objects stand on the
floor), z from the point range. ``obb_pca_reference`` is the readable loop the fast path is tested
against. Coverage is the observed surface (one ``cell`` x ``cell`` patch per occupied surface cell)
over the OBB's area without its bottom face (which rests on the floor or a support), clamped to 1.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from scene_model import AABB, OBB

from ._errors import SemanticsInputError
from ._lift import voxel_keys

F64 = npt.NDArray[np.float64]


def _pts(points: F64) -> F64:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        raise SemanticsInputError("points", "need at least one point")
    return p


def centroid(points: F64) -> tuple[float, float, float]:
    c = _pts(points).mean(axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))


def aabb(points: F64) -> AABB:
    p = _pts(points)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return AABB(
        min=(float(lo[0]), float(lo[1]), float(lo[2])), max=(float(hi[0]), float(hi[1]), float(hi[2]))
    )


def _yaw_from_cov(cxx: float, cxy: float, cyy: float) -> float:
    # principal axis angle of a 2x2 covariance, in [-pi/2, pi/2)
    return 0.5 * math.atan2(2.0 * cxy, cxx - cyy)


def obb_pca(points: F64) -> OBB:
    """Gravity-aligned oriented box: yaw from the floor-plane PCA of ``points``."""
    p = _pts(points)
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    cov = xy.T @ xy / max(1, p.shape[0])
    yaw = _yaw_from_cov(float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1]))
    return _box_at_yaw(p, yaw)


def _box_at_yaw(p: F64, yaw: float) -> OBB:
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    local = p @ R  # coordinates along the box axes (R^T p)
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = (lo + hi) / 2
    center = R @ mid
    ext = hi - lo
    return OBB(
        center=(float(center[0]), float(center[1]), float(center[2])),
        extent=(float(ext[0]), float(ext[1]), float(ext[2])),
        rotation=(
            (float(R[0, 0]), float(R[0, 1]), float(R[0, 2])),
            (float(R[1, 0]), float(R[1, 1]), float(R[1, 2])),
            (float(R[2, 0]), float(R[2, 1]), float(R[2, 2])),
        ),
    )


def obb_pca_reference(points: F64) -> OBB:
    """Slow oracle: covariance by explicit sums, eigenvector by ``numpy.linalg.eigh``."""
    p = _pts(points)
    n = p.shape[0]
    mx = sum(float(q[0]) for q in p) / n
    my = sum(float(q[1]) for q in p) / n
    cxx = sum((float(q[0]) - mx) ** 2 for q in p) / n
    cyy = sum((float(q[1]) - my) ** 2 for q in p) / n
    cxy = sum((float(q[0]) - mx) * (float(q[1]) - my) for q in p) / n
    w, v = np.linalg.eigh(np.array([[cxx, cxy], [cxy, cyy]]))
    major = v[:, int(np.argmax(w))]
    yaw = math.atan2(float(major[1]), float(major[0]))
    # the same axis up to sign: bring into [-pi/2, pi/2)
    if yaw >= math.pi / 2:
        yaw -= math.pi
    if yaw < -math.pi / 2:
        yaw += math.pi
    return _box_at_yaw(p, yaw)


def surface_coverage(points: F64, box: OBB, cell: float) -> float:
    """Observed surface cells x cell^2 over the box's area without its bottom face, in [0, 1]."""
    p = _pts(points)
    cells = np.unique(voxel_keys(p, cell)).size
    ex, ey, ez = box.extent
    area = ex * ey + 2 * ez * (ex + ey)
    if area <= cell * cell:
        return 1.0
    return float(min(1.0, cells * cell * cell / area))
