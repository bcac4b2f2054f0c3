"""Tile-based CPU rasterizer in numba: forward + hand-written backward, wrapped as a torch autograd Function.

The projection (EWA, SH colour) stays in torch (``project``), so its gradients come from autograd; numba does
the per-pixel alpha compositing and its exact adjoint. Same rules as ``render_sorted`` and the dense
reference: each Gaussian covers the pixels of its 3-sigma box (``floor(x -+ r)`` clamped to the image),
alpha = min(0.99, o * exp(power)), pairs with power > 0 or alpha < 1/255 skipped, no early termination,
the background shows through the remaining transmittance (treated as a constant: no gradient).

Layout: the image is cut into 16x16 tiles; every tile gets the list of Gaussians whose box touches it,
in global depth order (packed rows, one per tile entry). Forward and backward are serial GIL-free kernels over a subset of the
tiles, run on a small thread pool (tiles dealt round-robin), with the tile's pixels in local buffers; each entry visits only the pixels of its box inside
the tile (front to back in the forward, back to front in the backward), so no pixel-entry pair outside a
box is ever tested. The backward recovers the transmittance by division by (1 - alpha) (float64) and
writes each entry's gradient into its own slot, reduced per Gaussian afterwards: no write races.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
import numpy as np
import torch

TILE = 16
_ALPHA_MIN = np.float32(1.0 / 255.0)
_ALPHA_MAX = np.float32(0.99)


@numba.njit(cache=True)
def _bin_tiles(
    order: np.ndarray, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray, tw: int, th: int
) -> tuple[np.ndarray, np.ndarray]:
    """Tile lists in depth order: ``start[t]..start[t+1]`` index ``ids`` (Gaussian indices)."""
    counts = np.zeros(tw * th + 1, np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        if x1[g] < x0[g]:
            continue
        for ty in range(y0[g] // TILE, y1[g] // TILE + 1):
            for tx in range(x0[g] // TILE, x1[g] // TILE + 1):
                counts[ty * tw + tx + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    ids = np.empty(start[-1], np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        if x1[g] < x0[g]:
            continue
        for ty in range(y0[g] // TILE, y1[g] // TILE + 1):
            for tx in range(x0[g] // TILE, x1[g] // TILE + 1):
                t = ty * tw + tx
                ids[fill[t]] = g
                fill[t] += 1
    return start, ids


@numba.njit(nogil=True, cache=True)
def _forward(
    tiles: np.ndarray,
    start: np.ndarray,
    box: np.ndarray,
    gp: np.ndarray,
    bg: np.ndarray,
    H: int,
    W: int,
    tw: int,
    out_c: np.ndarray,
    out_a: np.ndarray,
    out_d: np.ndarray,
    out_t: np.ndarray,
    hit: np.ndarray,
) -> None:
    for t in tiles:
        ty0, tx0 = (t // tw) * TILE, (t % tw) * TILE
        ty1, tx1 = min(H, ty0 + TILE) - 1, min(W, tx0 + TILE) - 1
        # the tile's pixels as local buffers; each entry (front to back) only visits its box
        T = np.ones((TILE, TILE), np.float64)
        acc = np.zeros((TILE, TILE, 4), np.float64)
        for e in range(start[t], start[t + 1]):
            bx0, bx1 = max(box[e, 0], tx0), min(box[e, 1], tx1)
            by0, by1 = max(box[e, 2], ty0), min(box[e, 3], ty1)
            for py in range(by0, by1 + 1):
                dy = np.float32(py) - gp[e, 1]
                for px in range(bx0, bx1 + 1):
                    dx = np.float32(px) - gp[e, 0]
                    power = np.float32(-0.5) * (gp[e, 2] * dx * dx + gp[e, 4] * dy * dy) - gp[e, 3] * dx * dy
                    if power > 0:
                        continue
                    alpha = min(_ALPHA_MAX, gp[e, 5] * np.exp(power))
                    if alpha < _ALPHA_MIN:
                        continue
                    ly, lx = py - ty0, px - tx0
                    w = alpha * T[ly, lx]
                    acc[ly, lx, 0] += w * gp[e, 6]
                    acc[ly, lx, 1] += w * gp[e, 7]
                    acc[ly, lx, 2] += w * gp[e, 8]
                    acc[ly, lx, 3] += w * gp[e, 9]
                    T[ly, lx] *= 1.0 - alpha
                    hit[e] = True
        for py in range(ty0, ty1 + 1):
            for px in range(tx0, tx1 + 1):
                ly, lx = py - ty0, px - tx0
                tt = T[ly, lx]
                out_c[py, px, 0] = acc[ly, lx, 0] + tt * bg[py, px, 0]
                out_c[py, px, 1] = acc[ly, lx, 1] + tt * bg[py, px, 1]
                out_c[py, px, 2] = acc[ly, lx, 2] + tt * bg[py, px, 2]
                out_a[py, px] = 1.0 - tt
                out_d[py, px] = acc[ly, lx, 3]
                out_t[py, px] = tt


@numba.njit(nogil=True, cache=True)
def _backward(
    tiles: np.ndarray,
    start: np.ndarray,
    box: np.ndarray,
    gp: np.ndarray,
    bg: np.ndarray,
    T_final: np.ndarray,
    g_c: np.ndarray,
    g_a: np.ndarray,
    g_d: np.ndarray,
    H: int,
    W: int,
    tw: int,
    pair: np.ndarray,
) -> None:
    """Per tile entry: d/d(x, y, conic a, b, c, opacity, r, g, b, depth) = 10 values into ``pair``."""
    for t in tiles:
        ty0, tx0 = (t // tw) * TILE, (t % tw) * TILE
        ty1, tx1 = min(H, ty0 + TILE) - 1, min(W, tx0 + TILE) - 1
        # per pixel: transmittance behind the current entry, and what lies behind it (colour . grad,
        # depth . grad, background included), walking the entries back to front
        T = np.zeros((TILE, TILE), np.float64)
        behind = np.zeros((TILE, TILE), np.float64)
        for py in range(ty0, ty1 + 1):
            for px in range(tx0, tx1 + 1):
                tt = T_final[py, px]
                T[py - ty0, px - tx0] = tt
                behind[py - ty0, px - tx0] = tt * (
                    bg[py, px, 0] * g_c[py, px, 0]
                    + bg[py, px, 1] * g_c[py, px, 1]
                    + bg[py, px, 2] * g_c[py, px, 2]
                )
        for e in range(start[t + 1] - 1, start[t] - 1, -1):
            bx0, bx1 = max(box[e, 0], tx0), min(box[e, 1], tx1)
            by0, by1 = max(box[e, 2], ty0), min(box[e, 3], ty1)
            a, b, c = gp[e, 2], gp[e, 3], gp[e, 4]
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            s4 = 0.0
            s5 = 0.0
            s6 = 0.0
            s7 = 0.0
            s8 = 0.0
            s9 = 0.0
            for py in range(by0, by1 + 1):
                dy = np.float32(py) - gp[e, 1]
                for px in range(bx0, bx1 + 1):
                    dx = np.float32(px) - gp[e, 0]
                    power = np.float32(-0.5) * (a * dx * dx + c * dy * dy) - b * dx * dy
                    if power > 0:
                        continue
                    G = np.exp(power)
                    raw = gp[e, 5] * G
                    alpha = min(_ALPHA_MAX, raw)
                    if alpha < _ALPHA_MIN:
                        continue
                    ly, lx = py - ty0, px - tx0
                    gr, gg, gb = g_c[py, px, 0], g_c[py, px, 1], g_c[py, px, 2]
                    gd = g_d[py, px]
                    Tb = T[ly, lx] / (1.0 - alpha)  # transmittance in front of this entry
                    T[ly, lx] = Tb
                    w = alpha * Tb
                    own = gp[e, 6] * gr + gp[e, 7] * gg + gp[e, 8] * gb + gp[e, 9] * gd
                    dL_da = Tb * own - (behind[ly, lx] - g_a[py, px] * T_final[py, px]) / (1.0 - alpha)
                    behind[ly, lx] += w * own
                    s6 += w * gr
                    s7 += w * gg
                    s8 += w * gb
                    s9 += w * gd
                    if raw <= _ALPHA_MAX:
                        s5 += dL_da * G
                        dp = dL_da * raw
                        s0 += dp * (a * dx + b * dy)
                        s1 += dp * (c * dy + b * dx)
                        s2 += dp * (-0.5 * dx * dx)
                        s3 += dp * (-dx * dy)
                        s4 += dp * (-0.5 * dy * dy)
            pair[e, 0] = s0
            pair[e, 1] = s1
            pair[e, 2] = s2
            pair[e, 3] = s3
            pair[e, 4] = s4
            pair[e, 5] = s5
            pair[e, 6] = s6
            pair[e, 7] = s7
            pair[e, 8] = s8
            pair[e, 9] = s9


@numba.njit(nogil=True, cache=True)
def _removal(
    tiles: np.ndarray,
    start: np.ndarray,
    box: np.ndarray,
    gp: np.ndarray,
    bg: np.ndarray,
    target: np.ndarray,
    H: int,
    W: int,
    tw: int,
    pair: np.ndarray,
) -> None:
    """Per tile entry: the change of the squared error (colours clamped to [0, 1], summed over channels and
    pixels) against ``target`` if that one Gaussian were removed, and the pixels it touches. Exact: with
    ``F`` the colour in front of the entry, ``T`` its transmittance and ``C`` the pixel's composite, the
    pixel without it is ``F + (C - F - T alpha c) / (1 - alpha)`` (everything behind, background included,
    gains the transmittance the entry took). A first pass composites ``C``; the second walks front to back."""
    for t in tiles:
        ty0, tx0 = (t // tw) * TILE, (t % tw) * TILE
        ty1, tx1 = min(H, ty0 + TILE) - 1, min(W, tx0 + TILE) - 1
        T = np.ones((TILE, TILE), np.float64)
        acc = np.zeros((TILE, TILE, 3), np.float64)
        for e in range(start[t], start[t + 1]):
            bx0, bx1 = max(box[e, 0], tx0), min(box[e, 1], tx1)
            by0, by1 = max(box[e, 2], ty0), min(box[e, 3], ty1)
            for py in range(by0, by1 + 1):
                dy = np.float32(py) - gp[e, 1]
                for px in range(bx0, bx1 + 1):
                    dx = np.float32(px) - gp[e, 0]
                    power = np.float32(-0.5) * (gp[e, 2] * dx * dx + gp[e, 4] * dy * dy) - gp[e, 3] * dx * dy
                    if power > 0:
                        continue
                    alpha = min(_ALPHA_MAX, gp[e, 5] * np.exp(power))
                    if alpha < _ALPHA_MIN:
                        continue
                    ly, lx = py - ty0, px - tx0
                    w = alpha * T[ly, lx]
                    for ch in range(3):
                        acc[ly, lx, ch] += w * gp[e, 6 + ch]
                    T[ly, lx] *= 1.0 - alpha
        C = np.empty((TILE, TILE, 3), np.float64)
        base = np.zeros((TILE, TILE), np.float64)  # the pixel's clamped squared error with every Gaussian
        for py in range(ty0, ty1 + 1):
            for px in range(tx0, tx1 + 1):
                ly, lx = py - ty0, px - tx0
                s = 0.0
                for ch in range(3):
                    c = acc[ly, lx, ch] + T[ly, lx] * bg[py, px, ch]
                    C[ly, lx, ch] = c
                    d = min(1.0, max(0.0, c)) - target[py, px, ch]
                    s += d * d
                base[ly, lx] = s
                T[ly, lx] = 1.0
                acc[ly, lx, 0] = 0.0
                acc[ly, lx, 1] = 0.0
                acc[ly, lx, 2] = 0.0
        for e in range(start[t], start[t + 1]):
            bx0, bx1 = max(box[e, 0], tx0), min(box[e, 1], tx1)
            by0, by1 = max(box[e, 2], ty0), min(box[e, 3], ty1)
            s_e = 0.0
            n_e = 0.0
            for py in range(by0, by1 + 1):
                dy = np.float32(py) - gp[e, 1]
                for px in range(bx0, bx1 + 1):
                    dx = np.float32(px) - gp[e, 0]
                    power = np.float32(-0.5) * (gp[e, 2] * dx * dx + gp[e, 4] * dy * dy) - gp[e, 3] * dx * dy
                    if power > 0:
                        continue
                    alpha = min(_ALPHA_MAX, gp[e, 5] * np.exp(power))
                    if alpha < _ALPHA_MIN:
                        continue
                    ly, lx = py - ty0, px - tx0
                    w = alpha * T[ly, lx]
                    s = 0.0
                    for ch in range(3):
                        f = acc[ly, lx, ch]
                        rem = f + (C[ly, lx, ch] - f - w * gp[e, 6 + ch]) / (1.0 - alpha)
                        d = min(1.0, max(0.0, rem)) - target[py, px, ch]
                        s += d * d
                        acc[ly, lx, ch] += w * gp[e, 6 + ch]
                    T[ly, lx] *= 1.0 - alpha
                    s_e += s - base[ly, lx]
                    n_e += 1.0
            pair[e, 0] = s_e
            pair[e, 1] = n_e


@numba.njit(cache=True)
def _reduce(ids: np.ndarray, pair: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, 10), np.float64)
    for e in range(ids.shape[0]):
        g = ids[e]
        for k in range(10):
            out[g, k] += pair[e, k]
    return out


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()
THREADS = max(1, os.cpu_count() or 1)


def _parallel(kernel: Any, n_tiles: int | np.ndarray, args: tuple[Any, ...], threads: int = 0) -> None:
    """Run a serial, GIL-free tile kernel on ``threads`` threads (0: one per core), tiles dealt round-robin
    (no OpenMP pool: one per process, and it fought Open3D's and torch's pools on this 2-core machine).
    ``n_tiles``: tiles 0 .. n_tiles - 1, or the int64 array of the tile indices to run."""
    global _POOL
    tiles = np.arange(n_tiles, dtype=np.int64) if isinstance(n_tiles, (int, np.integer)) else n_tiles
    k = min(threads if threads > 0 else THREADS, THREADS, len(tiles))
    if k <= 1:
        kernel(tiles, *args)
        return
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="gs-raster")
        pool = _POOL
    futures = [pool.submit(kernel, tiles[i::k], *args) for i in range(1, k)]
    kernel(tiles[0::k], *args)
    for f in futures:
        f.result()


def _np(t: torch.Tensor, dtype: Any = np.float32) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=dtype)


class _Composite(torch.autograd.Function):
    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        xy: torch.Tensor,
        conic: torch.Tensor,
        opac: torch.Tensor,
        color: torch.Tensor,
        depth: torch.Tensor,
        boxes: torch.Tensor,
        order: torch.Tensor,
        bg: torch.Tensor,
        H: int,
        W: int,
        threads: int,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        tw, th = (W + TILE - 1) // TILE, (H + TILE - 1) // TILE
        b = _np(boxes, np.int64)
        x0, x1, y0, y1 = (np.ascontiguousarray(b[:, i]) for i in range(4))
        start, ids = _bin_tiles(_np(order, np.int64), x0, x1, y0, y1, tw, th)
        # per tile entry, packed rows: box (x0, x1, y0, y1) and (x, y, conic a b c, opacity, rgb, depth)
        box = np.ascontiguousarray(b[ids], dtype=np.int32)
        packed = torch.cat([xy, conic, opac[:, None], color, depth[:, None]], 1)
        gp = _np(packed)[ids]
        bgn = _np(bg)
        c = np.empty((H, W, 3), np.float32)
        a = np.empty((H, W), np.float32)
        d = np.empty((H, W), np.float32)
        T = np.empty((H, W), np.float64)
        hit = np.zeros(box.shape[0], np.bool_)  # the entry contributed to some pixel
        _parallel(_forward, tw * th, (start, box, gp, bgn, H, W, tw, c, a, d, T, hit), threads)
        ctx.saved = (start, ids, box, gp, bgn, T, H, W, tw, xy.shape[0], threads, xy.device)
        visible = np.zeros(xy.shape[0], np.bool_)
        visible[ids[hit]] = True
        dev = xy.device
        vis = torch.from_numpy(visible).to(dev)
        ctx.mark_non_differentiable(vis)
        return torch.from_numpy(c).to(dev), torch.from_numpy(a).to(dev), torch.from_numpy(d).to(dev), vis

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: Any, g_c: torch.Tensor, g_a: torch.Tensor, g_d: torch.Tensor, _g_vis: torch.Tensor
    ) -> tuple[torch.Tensor | None, ...]:
        start, ids, box, gp, bgn, T, H, W, tw, n, threads, dev = ctx.saved
        zeros_hw = np.zeros((H, W), np.float32)
        gc = _np(g_c) if g_c is not None else np.zeros((H, W, 3), np.float32)
        ga = _np(g_a) if g_a is not None else zeros_hw
        gd = _np(g_d) if g_d is not None else zeros_hw
        pair = np.zeros((box.shape[0], 10), np.float64)
        _parallel(_backward, len(start) - 1, (start, box, gp, bgn, T, gc, ga, gd, H, W, tw, pair), threads)
        g = torch.from_numpy(_reduce(ids, pair, n).astype(np.float32))
        return (
            g[:, 0:2].to(dev),
            g[:, 2:5].to(dev),
            g[:, 5].to(dev),
            g[:, 6:9].to(dev),
            g[:, 9].to(dev),
            None,
            None,
            None,
            None,
            None,
            None,
        )


def removal_delta(
    xy: torch.Tensor,
    conic: torch.Tensor,
    opac: torch.Tensor,
    color: torch.Tensor,
    boxes: torch.Tensor,
    order: torch.Tensor,
    bg: torch.Tensor,
    target: torch.Tensor,
    H: int,
    W: int,
    threads: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per Gaussian: the change of the image's squared error against ``target`` [H, W, 3] if it alone were
    removed (negative: the view gets better without it) and the pixels it touches. No autograd."""
    tw, th = (W + TILE - 1) // TILE, (H + TILE - 1) // TILE
    b = _np(boxes, np.int64)
    x0, x1, y0, y1 = (np.ascontiguousarray(b[:, i]) for i in range(4))
    start, ids = _bin_tiles(_np(order, np.int64), x0, x1, y0, y1, tw, th)
    box = np.ascontiguousarray(b[ids], dtype=np.int32)
    packed = torch.cat([xy, conic, opac[:, None], color], 1).detach()
    gp = _np(packed)[ids]
    pair = np.zeros((box.shape[0], 10), np.float64)
    _parallel(_removal, tw * th, (start, box, gp, _np(bg), _np(target, np.float64), H, W, tw, pair), threads)
    red = _reduce(ids, pair, xy.shape[0])
    return torch.from_numpy(red[:, 0].copy()), torch.from_numpy(red[:, 1].copy())


def composite(
    xy: torch.Tensor,
    conic: torch.Tensor,
    opac: torch.Tensor,
    color: torch.Tensor,
    depth: torch.Tensor,
    boxes: torch.Tensor,
    order: torch.Tensor,
    bg: torch.Tensor,
    H: int,
    W: int,
    threads: int = 0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable compositing of projected Gaussians; ``boxes`` [N, 4] int (x0, x1, y0, y1; x1 < x0 =
    culled), ``order`` [N] the depth order, ``threads`` kernel threads (0: one per core). Returns colour [H,W,3], alpha [H,W], depth [H,W], visible [N]."""
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] = _Composite.apply(  # type: ignore[no-untyped-call]
        xy, conic, opac, color, depth, boxes, order, bg, H, W, threads
    )
    return out
