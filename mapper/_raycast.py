"""Our own TSDF raycaster (numba) over the ``VoxelBlockGrid``'s buffers: depth, colour and confidence.

Why not Open3D's ``VoxelBlockGrid.ray_cast``: in Open3D 0.20 its range estimation keeps a fragment
buffer that is only grown *after* a call needed more fragments than it holds ("Could not generate full
range map; allocated N fragments but needed M"). That call renders an incomplete map and, as measured
here, the call that overflows (or one shortly after) segfaults or marches forever: 4 of 5 runs of 100
random-size raycasts of the ICL living room (2 cm voxels, 120 frames) crashed or stalled, every time
within a call that had just printed the warning. This module needs no range map: every ray marches
from ``depth_min`` and skips unallocated blocks with a slab step to the block's exit.

The march follows Open3D's rules, so the result is what its raycast returns when it works:

- the TSDF sample of voxel ``g`` (global integer coordinates) sits at ``g * voxel_size``; the sample
  used while marching is the voxel whose cell ``[g, g + 1)`` holds the point;
- inside an allocated block the step is ``max(tsdf * trunc, voxel_size)``; a surface is a change from
  ``tsdf > 0`` to ``tsdf <= 0`` at a voxel with weight ``>= weight_threshold``; the hit is the linear
  zero crossing between the two samples (``t`` is the z-depth: rays are ``(x, y, 1)`` in the camera);
- colour and confidence are trilinear over the 8 voxels around the hit that have weight ``> 0``:
  colour normalised by the sum of their ratios (stored 0..255 -> 0..1), confidence
  ``sum(ratio * weight)`` (not normalised, as ``TSDFFusion.raycast`` always reported it).

``_march_rows_py`` is also the slow reference: tests run it uncompiled on a few rows against the compiled
kernel, and the whole result against Open3D's ``ray_cast`` on a grid small enough for it to be safe.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np

from ._kernels import _pool


def _voxel_py(lut: Any, lo: Any, sh: int, gx: int, gy: int, gz: int) -> int:
    """Flat buffer index of the voxel at global integer coordinates ``g`` in blocks of ``2**sh`` voxels a
    side, -1 where no block holds it. Shifts and masks, not integer divisions (~40 cycles each: the
    refinement around a hit looks up ~80 voxels, and the divisions were most of the raycast's time)."""
    R = 1 << sh
    m = R - 1
    bx = gx >> sh
    by = gy >> sh
    bz = gz >> sh
    ix, iy, iz = bx - lo[0], by - lo[1], bz - lo[2]
    if not (0 <= ix < lut.shape[2] and 0 <= iy < lut.shape[1] and 0 <= iz < lut.shape[0]):
        return -1
    buf = lut[iz, iy, ix]
    if buf < 0:
        return -1
    return int((((buf << sh) + (gz & m)) << (2 * sh)) + ((gy & m) << sh) + (gx & m))


def _trilinear_src(
    lut: Any, lo: Any, tsdf: Any, weight: Any, sh: int, vs: float, px: float, py: float, pz: float
) -> tuple[float, float]:
    """(TSDF, sum of ratios) trilinear over the 8 voxels around ``p`` that have weight > 0."""
    fxv = px / vs
    fyv = py / vs
    fzv = pz / vs
    x0 = np.int64(np.floor(fxv))
    y0 = np.int64(np.floor(fyv))
    z0 = np.int64(np.floor(fzv))
    rx, ry, rz = fxv - x0, fyv - y0, fzv - z0
    acc = 0.0
    sum_r = 0.0
    for k in range(8):
        ex = k & 1
        ey = (k >> 1) & 1
        ez = (k >> 2) & 1
        lin = _VOXEL(lut, lo, sh, x0 + ex, y0 + ey, z0 + ez)
        if lin < 0 or not weight[lin] > 0:
            continue
        r = (rx if ex else 1.0 - rx) * (ry if ey else 1.0 - ry) * (rz if ez else 1.0 - rz)
        acc += r * tsdf[lin]
        sum_r += r
    return (acc / sum_r if sum_r > 0 else 1.0), sum_r


def _march_src(
    r0: int,
    r1: int,
    lut: Any,  # [dz, dy, dx] int64 buffer index of block (lo + (x, y, z)), -1 if none
    lo: Any,  # [3] int64 first block coordinate of the lut
    tsdf: Any,  # [cap * R^3] float32
    weight: Any,  # [cap * R^3] float32
    color: Any,  # [cap * R^3, 3] float32 (0..255)
    cam: Any,  # [12] float64: R (row-major, world-from-camera) then the camera centre
    intr: Any,  # [4] float64: fx, fy, cx, cy
    params: Any,  # [7] float64: voxel size, truncation, depth_min, depth_max, weight threshold, R, window
    prior: Any,  # [H, W] float32 expected depth (0: none) when params[6] > 0, else unused ([1, 1])
    out_depth: Any,  # [H, W] float32
    out_color: Any,  # [H, W, 3] float32
    out_weight: Any,  # [H, W] float32
) -> int:
    W = out_depth.shape[1]
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    vs, trunc, dmin, dmax, wthr = params[0], params[1], params[2], params[3], params[4]
    R = np.int64(params[5])  # a power of two (FusionConfig checks)
    sh = np.int64(0)
    while (np.int64(1) << sh) < R:
        sh += 1
    window = params[6]
    bs = vs * R
    ox, oy, oz = cam[9], cam[10], cam[11]
    hits = 0
    for v in range(r0, r1):
        yc = (v - cy) / fy
        for u in range(W):
            xc = (u - cx) / fx
            dx = cam[0] * xc + cam[1] * yc + cam[2]
            dy = cam[3] * xc + cam[4] * yc + cam[5]
            dz = cam[6] * xc + cam[7] * yc + cam[8]
            idx = 1.0 / dx if dx != 0 else 0.0
            idy = 1.0 / dy if dy != 0 else 0.0
            idz = 1.0 / dz if dz != 0 else 0.0
            t = dmin
            t_end = dmax
            if window > 0:  # march only [prior - window, prior + window] where a prior depth is given
                pz0 = prior[v, u]
                if pz0 < 0:  # not wanted: left empty
                    continue
                if pz0 > 0:
                    t = max(dmin, pz0 - window)
                    t_end = min(dmax, pz0 + window)
            t_prev = t
            s_prev = -1.0
            s = 1.0
            found = False
            while t < t_end:
                px = ox + t * dx
                py = oy + t * dy
                pz = oz + t * dz
                gx = np.int64(np.floor(px / vs))
                gy = np.int64(np.floor(py / vs))
                gz = np.int64(np.floor(pz / vs))
                lin = _VOXEL(lut, lo, sh, gx, gy, gz)
                if lin < 0:
                    bx = gx >> sh
                    by = gy >> sh
                    bz = gz >> sh
                    # no block: jump to where the ray leaves this block's box (+ a hair)
                    tx = ((bx + 1) * bs - px) * idx if dx > 0 else ((bx * bs - px) * idx if dx < 0 else dmax)
                    ty = ((by + 1) * bs - py) * idy if dy > 0 else ((by * bs - py) * idy if dy < 0 else dmax)
                    tz = ((bz + 1) * bs - pz) * idz if dz > 0 else ((bz * bs - pz) * idz if dz < 0 else dmax)
                    t_prev = t
                    t += min(tx, ty, tz) + 1e-4 * vs
                    s = 1.0  # leaving free (unallocated) space: the next sample may be a front face
                    continue
                s_prev = s
                s = tsdf[lin]
                w = weight[lin]
                if s_prev > 0 and w >= wthr and s <= 0:
                    found = True
                    break
                t_prev = t
                step = s * trunc
                t += step if step > vs else vs
            if not found:
                continue
            ti = (t * s_prev - t_prev * s) / (s_prev - s)
            # refine on the trilinear TSDF: the nearest-voxel samples of the march lag the ray by up
            # to a voxel (a ~half-voxel bias toward the camera, measured); scan [t_prev - vs, t + vs]
            # in half voxels for the first + -> - change, then two secant steps inside it
            a = t_prev - vs
            fa, ra = _TRI(lut, lo, tsdf, weight, sh, vs, ox + a * dx, oy + a * dy, oz + a * dz)
            b_end = t + vs
            hstep = 0.5 * vs
            bracket = False
            b = a
            fb = fa
            while b < b_end:
                b = a + hstep
                fb, rb = _TRI(lut, lo, tsdf, weight, sh, vs, ox + b * dx, oy + b * dy, oz + b * dz)
                if ra > 0.5 and rb > 0.5 and fa > 0 and fb <= 0:
                    bracket = True
                    break
                a, fa, ra = b, fb, rb
            if bracket:
                for _ in range(2):
                    m = a + (b - a) * fa / (fa - fb)
                    fm, _rm = _TRI(lut, lo, tsdf, weight, sh, vs, ox + m * dx, oy + m * dy, oz + m * dz)
                    if fm > 0:
                        a, fa = m, fm
                    else:
                        b, fb = m, fm
                ti = a + (b - a) * fa / (fa - fb)
            px = ox + ti * dx
            py = oy + ti * dy
            pz = oz + ti * dz
            fxv = px / vs
            fyv = py / vs
            fzv = pz / vs
            x0 = np.int64(np.floor(fxv))
            y0 = np.int64(np.floor(fyv))
            z0 = np.int64(np.floor(fzv))
            rx, ry, rz = fxv - x0, fyv - y0, fzv - z0
            sum_r = 0.0
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            wsum = 0.0
            for k in range(8):
                ex = k & 1
                ey = (k >> 1) & 1
                ez = (k >> 2) & 1
                lin = _VOXEL(lut, lo, sh, x0 + ex, y0 + ey, z0 + ez)
                if lin < 0:
                    continue
                wk = weight[lin]
                if not wk > 0:
                    continue
                r = (rx if ex else 1.0 - rx) * (ry if ey else 1.0 - ry) * (rz if ez else 1.0 - rz)
                sum_r += r
                c0 += r * color[lin, 0]
                c1 += r * color[lin, 1]
                c2 += r * color[lin, 2]
                wsum += r * wk
            out_depth[v, u] = ti
            out_weight[v, u] = wsum
            if sum_r > 0:
                out_color[v, u, 0] = min(max(c0 / (sum_r * 255.0), 0.0), 1.0)
                out_color[v, u, 1] = min(max(c1 / (sum_r * 255.0), 0.0), 1.0)
                out_color[v, u, 2] = min(max(c2 / (sum_r * 255.0), 0.0), 1.0)
            hits += 1
    return hits


def _jit(fn: Any) -> Any:
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)


def _with_globals(fn: Any, **names: Any) -> Any:
    """``fn``'s code over this module's globals with ``names`` replaced: the pure-Python reference runs the
    very source the compiled kernel is built from, calling the Python helpers instead of the compiled ones."""
    g = dict(globals())
    g.update(names)
    return types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)


# The compiled kernels are module-level functions calling compiled helpers through module globals
# (``_VOXEL``, ``_TRI``): numba's on-disk cache then finds them again in the next process. (Closures made by
# a factory were compiled afresh in every process, ~6 s holding the GIL, and each run added a cache file.)
_voxel = _jit(_voxel_py)
_VOXEL = _voxel
_trilinear = _jit(_trilinear_src)
_TRI = _trilinear
_march_rows = cast(Callable[..., int], _jit(_march_src))
_trilinear_py = _with_globals(_trilinear_src, _VOXEL=_voxel_py)
_march_rows_py = _with_globals(_march_src, _VOXEL=_voxel_py, _TRI=_trilinear_py)


def block_lut(keys: np.ndarray, bufs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A dense ``[z, y, x]`` table of buffer indices over the blocks' bounding box (-1: no block)."""
    if keys.shape[0] == 0:
        return np.full((1, 1, 1), -1, np.int64), np.zeros(3, np.int64)
    k = keys.astype(np.int64)
    lo = k.min(axis=0)
    dims = k.max(axis=0) - lo + 1
    lut = np.full((int(dims[2]), int(dims[1]), int(dims[0])), -1, np.int64)
    rel = k - lo
    lut[rel[:, 2], rel[:, 1], rel[:, 0]] = bufs.astype(np.int64)
    return lut, lo


def march_args(
    lut: np.ndarray,
    lo: np.ndarray,
    tsdf: np.ndarray,
    weight: np.ndarray,
    color: np.ndarray,
    T_world_cam: np.ndarray,
    intr: tuple[float, float, float, float],
    params: tuple[float, float, float, float, float, int],
    out: tuple[np.ndarray, np.ndarray, np.ndarray],
    prior: tuple[np.ndarray, float] | None = None,
) -> tuple[Any, ...]:
    """The compiled kernel's arguments after ``(r0, r1)``: ``march_rows(r0, r1, *march_args(...))`` fills
    rows ``[r0, r1)`` of ``out`` = (depth [H, W], colour [H, W, 3], confidence [H, W]).

    ``prior`` = (expected depth [H, W] float32, window m): a pixel with an expected depth ``p > 0`` marches
    only ``[p - window, p + window]`` (a surface outside it is not seen there), one with ``p == 0`` the
    whole ``[depth_min, depth_max]``, and one with ``p < 0`` is skipped (left empty: not needed). A depth
    image of the same view is such a prior: the march then costs ~2 window instead of the whole range."""
    T = np.asarray(T_world_cam, np.float64)
    cam = np.concatenate([T[:3, :3].reshape(-1), T[:3, 3]]).astype(np.float64)
    if prior is None:
        pimg, window = np.zeros((1, 1), np.float32), 0.0
    else:
        pimg, window = np.ascontiguousarray(prior[0], np.float32), float(prior[1])
        if pimg.shape != out[0].shape or not window > 0:
            raise ValueError(f"prior must be [H, W] = {out[0].shape} with a window > 0")
    return (
        lut,
        lo,
        tsdf,
        weight,
        color,
        cam,
        np.asarray(intr, np.float64),
        np.asarray((*params, window), np.float64),
        pimg,
        *out,
    )


def march_rows(r0: int, r1: int, args: tuple[Any, ...], *, compiled: bool = True) -> int:
    """March rows ``[r0, r1)`` on the calling thread (``args`` from ``march_args``); returns the hits."""
    return int((_march_rows if compiled else _march_rows_py)(r0, r1, *args))


def raycast_grid(
    lut: np.ndarray,
    lo: np.ndarray,
    tsdf: np.ndarray,
    weight: np.ndarray,
    color: np.ndarray,
    T_world_cam: np.ndarray,
    intr: tuple[float, float, float, float],
    size: tuple[int, int],
    params: tuple[float, float, float, float, float, int],
    *,
    threads: int = 0,
    compiled: bool = True,
    prior: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth [H, W], colour [H, W, 3] (0..1) and confidence [H, W] seen from ``T_world_cam``.

    ``params`` = (voxel size, truncation m, depth_min, depth_max, weight threshold, block resolution);
    ``size`` = (width, height). The caller holds the grid's lock (no writer while rays read)."""
    width, height = size
    depth = np.zeros((height, width), np.float32)
    col = np.zeros((height, width, 3), np.float32)
    wgt = np.zeros((height, width), np.float32)
    args = march_args(lut, lo, tsdf, weight, color, T_world_cam, intr, params, (depth, col, wgt), prior)
    fn = _march_rows if compiled else _march_rows_py
    nt = min(max(1, threads or (os.cpu_count() or 1)), max(1, height // 8))
    if nt == 1 or not compiled:
        fn(0, height, *args)
    else:
        # interleave row bands so both threads get a similar share of the surface
        bands = [(height * k // (4 * nt), height * (k + 1) // (4 * nt)) for k in range(4 * nt)]
        mine = bands[0::nt]
        theirs = [bands[j::nt] for j in range(1, nt)]

        def run(rows: list[tuple[int, int]]) -> int:
            return sum(fn(a, b, *args) for a, b in rows)

        futs = [_pool().submit(run, rows) for rows in theirs]
        run(mine)
        for f in futs:
            f.result()
    return depth, col, wgt


def warm_up() -> None:
    """Load (or compile) the compiled kernels now: numba holds the GIL while it loads machine code
    (about 0.5 s from the cache, seconds to compile), which must not happen in a background thread
    while ingest runs."""
    lut = np.full((1, 1, 1), -1, np.int64)
    z = np.zeros(3, np.float32)
    raycast_grid(
        lut,
        np.zeros(3, np.int64),
        z,
        z,
        z.reshape(1, 3),
        np.eye(4),
        (1.0, 1.0, 0.0, 0.0),
        (1, 1),
        (0.02, 0.08, 0.1, 0.2, 1.0, 8),
        threads=1,
    )
