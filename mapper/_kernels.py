"""Compiled (numba) kernels for the mapper's hot loops.

``integrate_blocks``: the depth-weighted TSDF update written straight into the ``VoxelBlockGrid``'s own
buffers (numpy views of Open3D's CPU tensors), the blocks split over threads. It is the same update rule as the
torch reference in ``_fusion.py`` (``TSDFFusion._integrate_weighted``), in float32 like it:

    x_cam = R x + t;  u = x/z fx + cx;  v = y/z fy + cy;  D = depth[int(v + h), int(u + h)]
    (h = 0.5: the pixel whose centre is nearest; h = 0: Open3D's rule, the floor)
    valid: z > 0, 0 <= u <= W-1, 0 <= v <= H-1, 0 < D <= depth_max, D - z >= -trunc
    s = min(D - z, trunc) / trunc;  w = fixed_weight if > 0 else (sigma(z_ref) / (sigma0 + k2 D^2))^2
    tsdf = (tsdf W + s w) / (W + w);  colour = colour W/(W+w) + rgb (1 - W/(W+w));  W = min(W + w, max_weight)

``touch_blocks``: which blocks a depth frame touches, by Open3D's ``compute_unique_block_coordinates`` rule
(the same blocks), marked in a dense bitmap over the view frustum's box.

``cache=True`` keeps the machine code under ``__pycache__``: the first call in a fresh checkout compiles
(a few seconds), later processes load it. Open3D's grid layout: flat voxel index
``buf * R^3 + x + y R + z R^2``, world position ``(key R + local) voxel_size``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, cast

import numba
import numpy as np

# No numba parallel layer (prange): its OpenMP layer fought Open3D's OpenMP pool here (3x slower), its
# workqueue layer aborts when two threads launch parallel kernels at once (the Gaussian optimiser thread may),
# and the threading layer is one per process (shared with mapper.gaussians). Instead the serial kernel
# releases the GIL and our own threads each take a slice of the blocks (blocks are distinct: no races).
_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(
                max_workers=max(1, (os.cpu_count() or 1) - 1), thread_name_prefix="tsdf"
            )
        return _POOL


def _block_py(
    b: int,
    keys: Any,
    bufs: Any,
    tsdf: Any,
    weight: Any,
    color: Any,
    depth: Any,
    rgb: Any,
    cam: Any,
    intr: Any,
    params: Any,
    res: int,
) -> int:
    H, W = depth.shape
    voxel, trunc, dmax = params[0], params[1], params[2]
    s0, k2, sref, fixed = params[3], params[4], params[5], params[6]
    cap = params[7]  # <= 0: no cap
    half = params[8]  # 0.5: the nearest pixel; 0: Open3D's floor
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    r00, r01, r02, r10, r11, r12 = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5]
    r20, r21, r22, t0, t1, t2 = cam[6], cam[7], cam[8], cam[9], cam[10], cam[11]
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    itr = one / trunc
    base = bufs[b] * res * res * res
    kx, ky, kz = keys[b, 0] * res, keys[b, 1] * res, keys[b, 2] * res
    n = 0
    i = base
    for lz in range(res):
        Z = np.float32(kz + lz) * voxel
        for ly in range(res):
            Y = np.float32(ky + ly) * voxel
            ax = Y * r01 + Z * r02 + t0
            ay = Y * r11 + Z * r12 + t1
            az = Y * r21 + Z * r22 + t2
            for lx in range(res):
                X = np.float32(kx + lx) * voxel
                z = X * r20 + az
                if z > zero:
                    iz = one / z
                    u = (X * r00 + ax) * iz * fx + cx
                    v = (X * r10 + ay) * iz * fy + cy
                    if u >= zero and v >= zero and u <= wmax and v <= hmax:
                        ui = np.int64(u + half)
                        vi = np.int64(v + half)
                        D = depth[vi, ui]
                        sdf = D - z
                        if D > zero and D <= dmax and sdf >= -trunc:
                            s = min(sdf, trunc) * itr
                            w = fixed
                            if fixed <= zero:
                                q = sref / (s0 + k2 * D * D)
                                w = q * q
                            Wo = weight[i]
                            Wn = Wo + w
                            iW = one / Wn
                            a = Wo * iW
                            tsdf[i] = (tsdf[i] * Wo + s * w) * iW
                            color[i, 0] = color[i, 0] * a + np.float32(rgb[vi, ui, 0]) * (one - a)
                            color[i, 1] = color[i, 1] * a + np.float32(rgb[vi, ui, 1]) * (one - a)
                            color[i, 2] = color[i, 2] * a + np.float32(rgb[vi, ui, 2]) * (one - a)
                            weight[i] = Wn if cap <= zero or Wn <= cap else cap
                            n += 1
                i += 1
    return n


# no nnan/ninf: a NaN depth must still fail the comparisons
_FASTMATH = {"nsz", "arcp", "contract", "afn"}
_block = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)(_block_py)


def _integrate_range_py(
    lo: int,
    hi: int,
    keys: Any,  # [B, 3] int32 block coordinates
    bufs: Any,  # [B] int64 buffer index of each block
    tsdf: Any,  # [N * R^3] float32
    weight: Any,  # [N * R^3] float32
    color: Any,  # [N * R^3, 3] float32 (0..255)
    depth: Any,  # [H, W] float32 metres
    rgb: Any,  # [H, W, 3] uint8
    cam: Any,  # [12] float32: R (row-major 3x3, camera-from-world) then t
    intr: Any,  # [4] float32: fx, fy, cx, cy
    params: Any,  # [9] float32: voxel, trunc, depth_max, sigma0, k2, sigma_ref, fixed_weight (<= 0: noise),
    # max_weight (<= 0: none), pixel offset (0.5: nearest pixel, 0: Open3D's floor)
    res: int,
) -> int:
    n = 0
    for b in range(lo, hi):
        n += _block(b, keys, bufs, tsdf, weight, color, depth, rgb, cam, intr, params, res)
    return n


_compiled = cast(
    Callable[..., int], numba.njit(cache=True, nogil=True, error_model="numpy")(_integrate_range_py)
)


def integrate_blocks(
    keys: np.ndarray,
    bufs: np.ndarray,
    tsdf: np.ndarray,
    weight: np.ndarray,
    color: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    cam: np.ndarray,
    intr: np.ndarray,
    params: np.ndarray,
    res: int,
    threads: int = 0,
) -> int:
    """Update the voxels of ``keys``' blocks in place on ``threads`` threads (0: one per core); returns the
    number of voxels updated. The caller holds the grid's lock (no other writer)."""
    nb = int(keys.shape[0])
    nt = min(max(1, threads or (os.cpu_count() or 1)), max(1, nb // 32))
    args = (keys, bufs, tsdf, weight, color, depth, rgb, cam, intr, params, res)
    if nt == 1:
        return _compiled(0, nb, *args)
    cuts = [nb * k // nt for k in range(nt + 1)]
    futs = [_pool().submit(_compiled, cuts[k], cuts[k + 1], *args) for k in range(1, nt)]
    n = _compiled(cuts[0], cuts[1], *args)
    return n + sum(f.result() for f in futs)


def _touch_py(
    depth: Any,  # [H, W] float32 metres
    intr: Any,  # [4] float32: fx, fy, cx, cy
    cw: Any,  # [12] float32: R (row-major, world-from-camera) then the camera centre
    params: Any,  # [3] float32: block size, truncation, depth_max
    stride: int,
    lo: Any,  # [3] int64: the grid's first block coordinate
    dims: Any,  # [3] int64: the grid's size in blocks
    grid: Any,  # [prod(dims)] uint8, zeroed: set to 1 where a block is touched
) -> int:
    H, W = depth.shape
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    bs, trunc, dmax = params[0], params[1], params[2]
    zero = np.float32(0.0)
    n = 0
    for v in range(0, (H // stride) * stride, stride):
        yc = (np.float32(v) - cy) / fy
        for u in range(0, (W // stride) * stride, stride):
            d = depth[v, u]
            if not (d > zero and d < dmax):
                continue
            xc = (np.float32(u) - cx) / fx
            dx = cw[0] * xc + cw[1] * yc + cw[2]
            dy = cw[3] * xc + cw[4] * yc + cw[5]
            dz = cw[6] * xc + cw[7] * yc + cw[8]
            t = max(d - trunc, zero)
            step = (min(d + trunc, dmax) - t) / np.float32(3.0)
            for _ in range(4):
                bx = np.int64(np.floor((cw[9] + t * dx) / bs)) - lo[0]
                by = np.int64(np.floor((cw[10] + t * dy) / bs)) - lo[1]
                bz = np.int64(np.floor((cw[11] + t * dz) / bs)) - lo[2]
                if 0 <= bx < dims[0] and 0 <= by < dims[1] and 0 <= bz < dims[2]:
                    k = (bz * dims[1] + by) * dims[0] + bx
                    if grid[k] == 0:
                        grid[k] = 1
                        n += 1
                t += step
    return n


_touch = cast(Callable[..., int], numba.njit(cache=True, nogil=True, error_model="numpy")(_touch_py))


def touch_blocks(
    depth: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    T_world_cam: np.ndarray,
    block_size: float,
    trunc: float,
    depth_max: float,
    stride: int = 4,
) -> np.ndarray:
    """The blocks ``[B, 3] int32`` that a depth frame touches, as Open3D's
    ``compute_unique_block_coordinates`` selects them (every ``stride``-th pixel in each direction, four
    points on the ray from ``d - trunc`` to ``d + trunc``, clipped to ``[0, depth_max]``), with a dense
    per-frame bitmap over the view frustum's box instead of a concurrent hash set (~6x cheaper here)."""
    H, W = depth.shape
    far = np.float64(depth_max)
    corners = np.array(
        [[(u - cx) / fx * far, (v - cy) / fy * far, far] for u in (0.0, W - 1.0) for v in (0.0, H - 1.0)]
    )
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    pts = np.vstack([c[None], corners @ R.T + c])
    lo = np.floor(pts.min(0) / block_size).astype(np.int64) - 1
    dims = (np.floor(pts.max(0) / block_size).astype(np.int64) + 2 - lo).astype(np.int64)
    grid = np.zeros(int(np.prod(dims)), np.uint8)
    cw = np.concatenate([R.reshape(-1), c]).astype(np.float32)
    intr = np.array([fx, fy, cx, cy], np.float32)
    params = np.array([block_size, trunc, depth_max], np.float32)
    _touch(np.ascontiguousarray(depth, dtype=np.float32), intr, cw, params, stride, lo, dims, grid)
    idx = np.flatnonzero(grid)
    nx, ny = int(dims[0]), int(dims[1])
    out = np.stack([idx % nx, (idx // nx) % ny, idx // (nx * ny)], 1) + lo
    return np.ascontiguousarray(out, dtype=np.int32)


def _surface_crossings_py(
    keys: Any,  # [B, 3] int32 block coordinates
    bufs: Any,  # [B] int64 buffer index of each block
    lut: Any,  # [Z, Y, X] int64 buffer index of the block at (key - lo), -1: none
    lo: Any,  # [3] int64
    tsdf: Any,  # [N * R^3] float32
    weight: Any,  # [N * R^3] float32
    wmin: float,  # a voxel counts when its weight is above this
    res: int,
    voxel: float,
    out: Any,  # [M, 3] float64, written from row 0 when ``fill`` (else only counted)
    fill: bool,
) -> int:
    n = 0
    r3 = res * res * res
    nz, ny, nx = lut.shape
    for b in range(keys.shape[0]):
        base = bufs[b] * r3
        kx, ky, kz = keys[b, 0], keys[b, 1], keys[b, 2]
        for lz in range(res):
            for ly in range(res):
                for lx in range(res):
                    i = base + lx + ly * res + lz * res * res
                    w0 = weight[i]
                    if not w0 > wmin:
                        continue
                    t0 = tsdf[i]
                    for ax in range(3):  # the neighbour at +1 along each axis, across a block face too
                        x, y, z = lx + (ax == 0), ly + (ax == 1), lz + (ax == 2)
                        j = base
                        if x == res or y == res or z == res:
                            bx = kx + (x == res) - lo[0]
                            by = ky + (y == res) - lo[1]
                            bz = kz + (z == res) - lo[2]
                            if bx >= nx or by >= ny or bz >= nz:
                                continue
                            nb = lut[bz, by, bx]
                            if nb < 0:
                                continue
                            j = nb * r3
                            x, y, z = x % res, y % res, z % res
                        j += x + y * res + z * res * res
                        if not weight[j] > wmin:
                            continue
                        t1 = tsdf[j]
                        if t0 * t1 < 0:
                            if fill:
                                r = t0 / (t0 - t1)
                                out[n, 0] = (kx * res + lx + (r if ax == 0 else 0.0)) * voxel
                                out[n, 1] = (ky * res + ly + (r if ax == 1 else 0.0)) * voxel
                                out[n, 2] = (kz * res + lz + (r if ax == 2 else 0.0)) * voxel
                            n += 1
    return n


_crossings = cast(
    Callable[..., int], numba.njit(cache=True, nogil=True, error_model="numpy")(_surface_crossings_py)
)


def surface_crossings(
    keys: np.ndarray,
    bufs: np.ndarray,
    lut: np.ndarray,
    lo: np.ndarray,
    tsdf: np.ndarray,
    weight: np.ndarray,
    wmin: float,
    res: int,
    voxel: float,
) -> np.ndarray:
    """``[M, 3]`` float64 world positions of the TSDF's zero crossings, by Open3D's
    ``VoxelBlockGrid.extract_point_cloud`` rule: for each voxel of ``keys``' blocks whose weight is above
    ``wmin`` and each axis, where the voxel at +1 along it (in the next block across a face, ``lut`` /
    ``lo`` from ``_raycast.block_lut``) has a weight above ``wmin`` and the other sign, the point where the
    TSDF interpolates linearly to 0 between the two voxels' positions. ``TSDFFusion.surface_positions``;
    Open3D's extraction (``TSDFFusion.surface_points``) is its oracle. The caller holds the grid's lock."""
    args = (keys, bufs, lut, lo, tsdf, weight, np.float32(wmin), res, float(voxel))
    n = _crossings(*args, np.empty((0, 3), np.float64), False)  # count, then fill exactly that many rows
    out = np.empty((n, 3), np.float64)
    _crossings(*args, out, True)
    return out
