"""Detection box -> instance mask: from depth (the default with RGB-D), GrabCut (colour only), or the box.

``depth``: a pixel inside the box is the object when it is nearer than the background of its row by a
margin. The row's background is the median depth of thin strips just outside the box's left and right
edges (5 rows smoothed), interpolated across the box in inverse depth: a chair in front of a wall or
above a floor is nearer than the wall/floor seen beside it on the same image row. Then a 3x3 opening
and the connected component through the box centre. A flat object on a wall (a TV) is not nearer than
its wall: when less than ``min_mask_fraction`` of the box is foreground, the pixels within a depth band
around the box centre's depth are taken instead. ``background_depth_reference`` is the loop oracle of
``background_depth``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._learned_config import LearnedSegmenterConfig

U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]
BoolArr = npt.NDArray[np.bool_]
BoxLike = Sequence[float] | npt.NDArray[np.floating[Any]]


def _clip_box(box: BoxLike, h: int, w: int) -> tuple[int, int, int, int]:
    x0 = int(np.clip(np.floor(box[0]), 0, w - 1))
    y0 = int(np.clip(np.floor(box[1]), 0, h - 1))
    x1 = int(np.clip(np.ceil(box[2]), x0 + 1, w))
    y1 = int(np.clip(np.ceil(box[3]), y0 + 1, h))
    return x0, y0, x1, y1


def _side_columns(box: tuple[int, int, int, int], strip: int, width: int) -> tuple[list[int], list[int]]:
    x0, _, x1, _ = box
    left = [c for c in range(x0 - strip, x0) if c >= 0]
    right = [c for c in range(x1, x1 + strip) if c < width]
    return left, right


def _windowed_median(s: F32, smooth: int) -> F32:
    """Per row of ``s`` [n, k] (NaN = no value), the median over rows r-smooth..r+smooth."""
    n = s.shape[0]
    if s.shape[1] == 0:
        return np.full(n, np.nan, np.float32)
    padded = np.pad(s, ((smooth, smooth), (0, 0)), constant_values=np.nan)
    flat = np.lib.stride_tricks.sliding_window_view(padded, (2 * smooth + 1, s.shape[1]))[:, 0].reshape(n, -1)
    out = np.full(n, np.nan, np.float32)
    have = np.isfinite(flat).any(axis=1)
    if have.any():
        out[have] = np.nanmedian(flat[have], axis=1)
    return out


def _fill_nearest(v: F32) -> F32:
    """NaN entries take the value of the nearest finite entry (ties: the earlier one)."""
    have = np.isfinite(v)
    if not have.any() or have.all():
        return v
    idx = np.nonzero(have)[0]
    filled: F32 = v[idx[np.abs(np.arange(v.size)[:, None] - idx[None, :]).argmin(axis=1)]]
    return filled


def background_depth(depth: F32, box: tuple[int, int, int, int], strip: int, smooth: int = 2) -> F32:
    """[box rows, box cols] the depth the background would have inside the box, from what is seen
    beside it. Per side (left, right), the median valid depth of the ``strip`` columns just outside
    the box over rows r-smooth..r+smooth, rows without one filled from the nearest row; then along
    each row inverse depth is interpolated linearly between the two sides, which is exact for a plane
    (1/z is affine in the image for a planar surface): an oblique wall or the floor behind an object.
    One side only: that side's depth. Neither: all NaN."""
    x0, y0, x1, y1 = box
    left, right = _side_columns(box, strip, depth.shape[1])
    rows = depth[y0:y1].astype(np.float32)
    rows = np.where(np.isfinite(rows) & (rows > 0), rows, np.nan).astype(np.float32)
    n = y1 - y0
    zl = _fill_nearest(_windowed_median(rows[:, left], smooth)) if left else np.full(n, np.nan, np.float32)
    zr = _fill_nearest(_windowed_median(rows[:, right], smooth)) if right else np.full(n, np.nan, np.float32)
    if not np.isfinite(zl).any():
        zl = zr
    if not np.isfinite(zr).any():
        zr = zl
    # the strips' centres are at x0 - (strip+1)/2 and x1 - 1 + (strip+1)/2 (only their columns in range)
    xl = float(np.mean(left)) if left else float(x0)
    xr = float(np.mean(right)) if right else float(x1 - 1)
    t = ((np.arange(x0, x1, dtype=np.float64) - xl) / max(xr - xl, 1e-9))[None, :]
    inv = (1.0 / zl.astype(np.float64))[:, None] * (1 - t) + (1.0 / zr.astype(np.float64))[:, None] * t
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(inv > 0, 1.0 / inv, np.nan)
    bg: F32 = out.astype(np.float32)
    return bg


def background_depth_reference(
    depth: F32, box: tuple[int, int, int, int], strip: int, smooth: int = 2
) -> F32:
    """Loop version of ``background_depth`` (the tests' oracle)."""
    x0, y0, x1, y1 = box
    w = depth.shape[1]
    n = y1 - y0

    def side(cols: list[int]) -> list[float | None]:
        raw: list[float | None] = []
        for r in range(n):
            vals = []
            for rr in range(max(r - smooth, 0), min(r + smooth + 1, n)):
                for c in cols:
                    d = float(depth[y0 + rr, c])
                    if np.isfinite(d) and d > 0:
                        vals.append(d)
            raw.append(float(np.median(vals)) if vals else None)
        have = [i for i, v in enumerate(raw) if v is not None]
        return [raw[min(have, key=lambda i: (abs(i - r), i))] if have else None for r in range(n)]

    left = [c for c in range(x0 - strip, x0) if c >= 0]
    right = [c for c in range(x1, x1 + strip) if c < w]
    zl = side(left) if left else [None] * n
    zr = side(right) if right else [None] * n
    if all(v is None for v in zl):
        zl = zr
    if all(v is None for v in zr):
        zr = zl
    xl = sum(left) / len(left) if left else float(x0)
    xr = sum(right) / len(right) if right else float(x1 - 1)
    out = np.full((n, x1 - x0), np.nan, np.float32)
    for r in range(n):
        a, b = zl[r], zr[r]
        if a is None or b is None:
            continue
        for j, x in enumerate(range(x0, x1)):
            t = (x - xl) / max(xr - xl, 1e-9)
            inv = (1 - t) / a + t / b
            if inv > 0:
                out[r, j] = 1.0 / inv
    return out


def _component_through_center(fg: BoolArr, box_h: int, box_w: int) -> BoolArr:
    import cv2

    if not fg.any():
        return fg
    n, comp = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    if n <= 2:
        return fg
    cy0, cy1 = box_h // 4, max(box_h - box_h // 4, box_h // 4 + 1)
    cx0, cx1 = box_w // 4, max(box_w - box_w // 4, box_w // 4 + 1)
    central = comp[cy0:cy1, cx0:cx1]
    counts = np.bincount(central[central > 0].ravel(), minlength=n)
    if counts.sum() == 0:
        counts = np.bincount(comp[comp > 0].ravel(), minlength=n)
    best = int(counts.argmax())
    out: BoolArr = comp == best
    return out


def depth_mask(depth: F32, box: BoxLike, config: LearnedSegmenterConfig) -> BoolArr:
    """The object's pixels inside ``box`` (x0, y0, x1, y1 in pixels) from the depth image."""
    import cv2

    h, w = depth.shape
    x0, y0, x1, y1 = cb = _clip_box(box, h, w)
    d = depth[y0:y1, x0:x1]
    valid = np.isfinite(d) & (d > 0)
    bg = background_depth(depth, cb, config.strip_px)
    fg = np.zeros_like(valid)
    if np.isfinite(bg).any():
        margin = config.depth_margin_m + config.depth_margin_rel * bg
        with np.errstate(invalid="ignore"):
            fg = valid & (d < bg - margin)
        if fg.any():
            fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
        fg = _component_through_center(fg, y1 - y0, x1 - x0)
    if fg.sum() < config.min_mask_fraction * fg.size:
        bh, bw = y1 - y0, x1 - x0
        centre = d[
            bh * 3 // 10 : max(bh * 7 // 10, bh * 3 // 10 + 1),
            bw * 3 // 10 : max(bw * 7 // 10, bw * 3 // 10 + 1),
        ]
        cv = centre[np.isfinite(centre) & (centre > 0)]
        if cv.size:
            dc = float(np.median(cv))
            band = valid & (np.abs(d - dc) <= max(config.band_m, 0.05 * dc))
            fg = _component_through_center(band, bh, bw)
    out = np.zeros((h, w), bool)
    out[y0:y1, x0:x1] = fg
    return out


def grabcut_mask(color: U8, box: BoxLike, iterations: int = 3) -> BoolArr:
    """OpenCV GrabCut from the box (colour only)."""
    import cv2

    h, w = color.shape[:2]
    x0, y0, x1, y1 = _clip_box(box, h, w)
    out = np.zeros((h, w), bool)
    if x1 - x0 < 4 or y1 - y0 < 4:
        out[y0:y1, x0:x1] = True
        return out
    mask = np.zeros((h, w), np.uint8)
    bgd = np.zeros((1, 65), np.float64)
    fgd = np.zeros((1, 65), np.float64)
    bgr = np.ascontiguousarray(color[:, :, ::-1])
    try:
        cv2.grabCut(bgr, mask, (x0, y0, x1 - x0, y1 - y0), bgd, fgd, iterations, cv2.GC_INIT_WITH_RECT)
    except cv2.error:
        out[y0:y1, x0:x1] = True
        return out
    res: BoolArr = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
    return res


def box_mask(shape: tuple[int, int], box: BoxLike) -> BoolArr:
    h, w = shape
    x0, y0, x1, y1 = _clip_box(box, h, w)
    out = np.zeros((h, w), bool)
    out[y0:y1, x0:x1] = True
    return out
