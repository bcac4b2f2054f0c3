"""Lifting 2D masks to 3D through depth and pose, and voxel keys for 3D overlap.

Conventions (same as ``mapper.datasets.Frame``): depth ``[H, W] float32`` metres (0 = invalid), camera
frame OpenCV (x right, y down, z forward), ``T_world_cam`` maps camera coordinates to the map frame.
``backproject`` is the fast path; ``backproject_reference`` the per-pixel loop it is tested against.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._errors import SemanticsInputError

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

_BITS = 21
_OFF = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


def _check(
    depth: npt.NDArray[np.floating], K: F64, T_world_cam: F64, mask: npt.NDArray[np.bool_] | None
) -> None:
    if depth.ndim != 2:
        raise SemanticsInputError("depth", f"must be [H, W], got {depth.shape}")
    if np.asarray(K).shape != (3, 3):
        raise SemanticsInputError("K", f"must be [3, 3], got {np.asarray(K).shape}")
    if np.asarray(T_world_cam).shape != (4, 4) or not np.all(np.isfinite(T_world_cam)):
        raise SemanticsInputError("T_world_cam", "must be a finite [4, 4] matrix")
    if mask is not None and mask.shape != depth.shape:
        raise SemanticsInputError("mask", f"shape {mask.shape} differs from depth {depth.shape}")


def backproject(
    depth: npt.NDArray[np.floating],
    K: F64,
    T_world_cam: F64,
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    stride: int = 1,
    max_depth: float = 10.0,
) -> tuple[F64, I64]:
    """World points of the valid (0 < d <= max_depth) masked pixels on a ``stride`` grid.

    Returns ``points [N, 3] float64`` (map frame) and ``pixels [N, 2] int64`` (row, col).
    """
    _check(depth, K, T_world_cam, mask)
    if stride < 1:
        raise SemanticsInputError("stride", f"must be >= 1, got {stride}")
    d = np.asarray(depth, dtype=np.float64)[::stride, ::stride]
    valid = (d > 0) & (d <= max_depth) & np.isfinite(d)
    if mask is not None:
        valid &= mask[::stride, ::stride]
    rows, cols = np.nonzero(valid)
    z = d[rows, cols]
    v = rows.astype(np.float64) * stride
    u = cols.astype(np.float64) * stride
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    pc = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=1)
    pw = pc @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    pix = np.stack([rows * stride, cols * stride], axis=1).astype(np.int64)
    return pw, pix


def backproject_reference(
    depth: npt.NDArray[np.floating],
    K: F64,
    T_world_cam: F64,
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    stride: int = 1,
    max_depth: float = 10.0,
) -> tuple[F64, I64]:
    """Slow per-pixel oracle for ``backproject``."""
    _check(depth, K, T_world_cam, mask)
    pts: list[list[float]] = []
    pix: list[list[int]] = []
    Kinv = np.linalg.inv(K)
    h, w = depth.shape
    for r in range(0, h, stride):
        for c in range(0, w, stride):
            z = float(depth[r, c])
            if not (z > 0 and z <= max_depth and np.isfinite(z)):
                continue
            if mask is not None and not mask[r, c]:
                continue
            ray = Kinv @ np.array([c, r, 1.0])
            p = T_world_cam @ np.append(ray * z, 1.0)
            pts.append(p[:3].tolist())
            pix.append([r, c])
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3), np.asarray(pix, dtype=np.int64).reshape(-1, 2)


def voxel_keys(points: F64, voxel: float) -> I64:
    """One int64 key per point: its voxel ``floor(p / voxel)`` packed into 3 x 21 bits."""
    if voxel <= 0:
        raise SemanticsInputError("voxel", f"must be > 0, got {voxel}")
    ijk = np.floor(np.asarray(points, dtype=np.float64).reshape(-1, 3) / voxel).astype(np.int64)
    if ijk.size and (ijk.min() < -_OFF or ijk.max() >= _OFF):
        raise SemanticsInputError("points", f"outside the +-{_OFF * voxel:.0f} m key range")
    ijk += _OFF
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def key_centers(keys: I64, voxel: float) -> F64:
    """``[N, 3]`` voxel centres of ``keys``."""
    k = np.asarray(keys, dtype=np.int64)
    ijk = np.stack([(k >> (2 * _BITS)) & _MASK, (k >> _BITS) & _MASK, k & _MASK], axis=1) - _OFF
    return (ijk.astype(np.float64) + 0.5) * voxel
