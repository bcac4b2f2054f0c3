"""Tile-based CPU rasterizer in numba: forward + hand-written backward, wrapped as a torch autograd Function.

The projection (EWA, SH colour) stays in torch (``project``), so its gradients come from autograd; numba does
the per-pixel alpha compositing and its exact adjoint. Same rules as ``render_sorted`` and the dense
reference: each Gaussian covers the pixels of its 3-sigma box (``floor(x -+ r)`` clamped to the image),
alpha = min(0.99, o * exp(power)), pairs with power > 0 or alpha < 1/255 skipped, no early termination,
the background shows through the remaining transmittance (treated as a constant: no gradient).

Layout: the image is cut into 16x16 tiles; every tile gets the list of Gaussians whose box touches it,
in global depth order. Forward and backward run one tile per thread (``prange``). The backward walks each
pixel's list back to front, recovering the transmittance by division by (1 - alpha) (float64), and writes
each pair's gradient into a per-(tile, entry) slot, reduced per Gaussian afterwards: no write races.
"""

from __future__ import annotations

import os
from typing import Any

import numba
import numpy as np
import torch

if "NUMBA_THREADING_LAYER" not in os.environ:
    # OpenMP directly: the default search tries TBB first and warns when the installed TBB is too old
    setattr(numba.config, "THREADING_LAYER", "omp")  # noqa: B010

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


@numba.njit(parallel=True, cache=True)
def _forward(
    start: np.ndarray,
    ids: np.ndarray,
    x0: np.ndarray,
    x1: np.ndarray,
    y0: np.ndarray,
    y1: np.ndarray,
    xy: np.ndarray,
    conic: np.ndarray,
    opac: np.ndarray,
    color: np.ndarray,
    depth: np.ndarray,
    bg: np.ndarray,
    H: int,
    W: int,
    tw: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    out_c = np.empty((H, W, 3), np.float32)
    out_a = np.empty((H, W), np.float32)
    out_d = np.empty((H, W), np.float32)
    out_t = np.empty((H, W), np.float64)
    hit = np.zeros(ids.shape[0], np.bool_)  # the pair (tile entry) contributed to some pixel
    n_tiles = start.shape[0] - 1
    for t in numba.prange(n_tiles):
        ty, tx = t // tw, t % tw
        for py in range(ty * TILE, min(H, ty * TILE + TILE)):
            for px in range(tx * TILE, min(W, tx * TILE + TILE)):
                T = 1.0
                cr = 0.0
                cg = 0.0
                cb = 0.0
                dd = 0.0
                for e in range(start[t], start[t + 1]):
                    g = ids[e]
                    if px < x0[g] or px > x1[g] or py < y0[g] or py > y1[g]:
                        continue
                    dx = np.float32(px) - xy[g, 0]
                    dy = np.float32(py) - xy[g, 1]
                    power = (
                        np.float32(-0.5) * (conic[g, 0] * dx * dx + conic[g, 2] * dy * dy)
                        - conic[g, 1] * dx * dy
                    )
                    if power > 0:
                        continue
                    alpha = min(_ALPHA_MAX, opac[g] * np.exp(power))
                    if alpha < _ALPHA_MIN:
                        continue
                    w = alpha * T
                    cr += w * color[g, 0]
                    cg += w * color[g, 1]
                    cb += w * color[g, 2]
                    dd += w * depth[g]
                    T *= 1.0 - alpha
                    hit[e] = True
                out_c[py, px, 0] = cr + T * bg[py, px, 0]
                out_c[py, px, 1] = cg + T * bg[py, px, 1]
                out_c[py, px, 2] = cb + T * bg[py, px, 2]
                out_a[py, px] = 1.0 - T
                out_d[py, px] = dd
                out_t[py, px] = T
    return out_c, out_a, out_d, out_t, hit


@numba.njit(parallel=True, cache=True)
def _backward(
    start: np.ndarray,
    ids: np.ndarray,
    x0: np.ndarray,
    x1: np.ndarray,
    y0: np.ndarray,
    y1: np.ndarray,
    xy: np.ndarray,
    conic: np.ndarray,
    opac: np.ndarray,
    color: np.ndarray,
    depth: np.ndarray,
    bg: np.ndarray,
    T_final: np.ndarray,
    g_c: np.ndarray,
    g_a: np.ndarray,
    g_d: np.ndarray,
    H: int,
    W: int,
    tw: int,
) -> np.ndarray:
    """Per tile entry: d/d(x, y, conic a, b, c, opacity, r, g, b, depth) = 10 values."""
    pair = np.zeros((ids.shape[0], 10), np.float64)
    n_tiles = start.shape[0] - 1
    for t in numba.prange(n_tiles):
        ty, tx = t // tw, t % tw
        for py in range(ty * TILE, min(H, ty * TILE + TILE)):
            for px in range(tx * TILE, min(W, tx * TILE + TILE)):
                T = T_final[py, px]
                gr, gg, gb = g_c[py, px, 0], g_c[py, px, 1], g_c[py, px, 2]
                ga, gd = g_a[py, px], g_d[py, px]
                # what lies behind the current Gaussian, as seen through it (colour . grad, depth . grad)
                behind = T * (bg[py, px, 0] * gr + bg[py, px, 1] * gg + bg[py, px, 2] * gb)
                T_N = T
                for e in range(start[t + 1] - 1, start[t] - 1, -1):
                    g = ids[e]
                    if px < x0[g] or px > x1[g] or py < y0[g] or py > y1[g]:
                        continue
                    dx = np.float32(px) - xy[g, 0]
                    dy = np.float32(py) - xy[g, 1]
                    power = (
                        np.float32(-0.5) * (conic[g, 0] * dx * dx + conic[g, 2] * dy * dy)
                        - conic[g, 1] * dx * dy
                    )
                    if power > 0:
                        continue
                    G = np.exp(power)
                    raw = opac[g] * G
                    alpha = min(_ALPHA_MAX, raw)
                    if alpha < _ALPHA_MIN:
                        continue
                    T = T / (1.0 - alpha)  # transmittance in front of this Gaussian
                    w = alpha * T
                    own = color[g, 0] * gr + color[g, 1] * gg + color[g, 2] * gb + depth[g] * gd
                    dL_da = T * own - (behind - ga * T_N) / (1.0 - alpha)
                    behind += w * own
                    pair[e, 6] += w * gr
                    pair[e, 7] += w * gg
                    pair[e, 8] += w * gb
                    pair[e, 9] += w * gd
                    if raw <= _ALPHA_MAX:
                        pair[e, 5] += dL_da * G
                        dp = dL_da * raw
                        a, b, c = conic[g, 0], conic[g, 1], conic[g, 2]
                        pair[e, 0] += dp * (a * dx + b * dy)
                        pair[e, 1] += dp * (c * dy + b * dx)
                        pair[e, 2] += dp * (-0.5 * dx * dx)
                        pair[e, 3] += dp * (-dx * dy)
                        pair[e, 4] += dp * (-0.5 * dy * dy)
    return pair


@numba.njit(cache=True)
def _reduce(ids: np.ndarray, pair: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, 10), np.float64)
    for e in range(ids.shape[0]):
        g = ids[e]
        for k in range(10):
            out[g, k] += pair[e, k]
    return out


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
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        tw, th = (W + TILE - 1) // TILE, (H + TILE - 1) // TILE
        b = _np(boxes, np.int64)
        x0, x1, y0, y1 = (np.ascontiguousarray(b[:, i]) for i in range(4))
        start, ids = _bin_tiles(_np(order, np.int64), x0, x1, y0, y1, tw, th)
        arrs = (_np(xy), _np(conic), _np(opac), _np(color), _np(depth), _np(bg))
        c, a, d, T, hit = _forward(start, ids, x0, x1, y0, y1, *arrs, H, W, tw)
        ctx.saved = (start, ids, x0, x1, y0, y1, arrs, T, H, W, tw, xy.shape[0])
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
        start, ids, x0, x1, y0, y1, arrs, T, H, W, tw, n = ctx.saved
        zeros_hw = np.zeros((H, W), np.float32)
        gc = _np(g_c) if g_c is not None else np.zeros((H, W, 3), np.float32)
        ga = _np(g_a) if g_a is not None else zeros_hw
        gd = _np(g_d) if g_d is not None else zeros_hw
        pair = _backward(start, ids, x0, x1, y0, y1, *arrs, T, gc, ga, gd, H, W, tw)  # type: ignore[call-arg]
        g = torch.from_numpy(_reduce(ids, pair, n).astype(np.float32))
        dev = g_c.device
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
        )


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
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable compositing of projected Gaussians; ``boxes`` [N, 4] int (x0, x1, y0, y1; x1 < x0 =
    culled), ``order`` [N] the depth order. Returns colour [H,W,3], alpha [H,W], depth [H,W], visible [N]."""
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] = _Composite.apply(  # type: ignore[no-untyped-call]
        xy, conic, opac, color, depth, boxes, order, bg, H, W
    )
    return out
