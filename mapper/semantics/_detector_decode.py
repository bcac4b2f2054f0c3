"""Detector heads -> boxes: CenterNet and NanoDet decoding, and greedy NMS (all NumPy, input pixels)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]


def nms(boxes: F32, scores: F32, iou: float) -> list[int]:
    """Greedy NMS; indices kept, best score first."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    area = np.maximum(boxes[:, 2] - boxes[:, 0], 0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0)
    suppressed = np.zeros(len(boxes), bool)
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        xx0 = np.maximum(boxes[i, 0], boxes[:, 0])
        yy0 = np.maximum(boxes[i, 1], boxes[:, 1])
        xx1 = np.minimum(boxes[i, 2], boxes[:, 2])
        yy1 = np.minimum(boxes[i, 3], boxes[:, 3])
        inter = np.maximum(xx1 - xx0, 0) * np.maximum(yy1 - yy0, 0)
        union = area[i] + area - inter
        suppressed |= inter > iou * np.maximum(union, 1e-9)
    return keep


def decode_centernet(
    heatmap: F32, sides: F32, input_size: int, min_score: float
) -> tuple[F32, F32, npt.NDArray[np.int64]]:
    """CenterNet head -> boxes in input pixels. ``heatmap`` [g, g, C] (sigmoid), ``sides`` [g, g, 4] =
    left, top, right, bottom distances in input pixels from the cell's corner point ``cell * stride``
    (the graph's own decoding). Peaks = 3x3 local maxima above ``min_score``."""
    from scipy.ndimage import maximum_filter

    g = heatmap.shape[0]
    stride = input_size / g
    peak = maximum_filter(heatmap, size=(3, 3, 1), mode="constant", cval=-np.inf)
    ys, xs, cs = np.nonzero((heatmap == peak) & (heatmap >= min_score))
    sc = heatmap[ys, xs, cs].astype(np.float32)
    lt = sides[ys, xs]
    cx, cy = xs * stride, ys * stride
    boxes = np.stack([cx - lt[:, 0], cy - lt[:, 1], cx + lt[:, 2], cy + lt[:, 3]], axis=1).astype(np.float32)
    return boxes, sc, cs.astype(np.int64)


def decode_nanodet(
    cls_levels: Sequence[F32], reg_levels: Sequence[F32], input_size: int, min_score: float
) -> tuple[F32, F32, npt.NDArray[np.int64]]:
    """NanoDet GFL head -> boxes in input pixels. Per level: ``cls`` [g*g, C] (sigmoid), ``reg``
    [g*g, 4*(R+1)] distance distributions (softmax over R+1 bins, expectation x stride), cell centres
    at ``(i + 0.5) * stride``. One box per cell: its best class."""
    boxes, scores, classes = [], [], []
    for cls, reg in zip(cls_levels, reg_levels, strict=True):
        n = cls.shape[0]
        g = round(float(np.sqrt(n)))
        stride = input_size / g
        best = cls.argmax(axis=1)
        sc = cls[np.arange(n), best]
        keep = np.nonzero(sc >= min_score)[0]
        if keep.size == 0:
            continue
        r = reg[keep].reshape(keep.size, 4, -1).astype(np.float64)
        p = np.exp(r - r.max(axis=2, keepdims=True))
        p /= p.sum(axis=2, keepdims=True)
        dist = (p * np.arange(r.shape[2])).sum(axis=2) * stride
        cy, cx = np.divmod(keep, g)
        cxp, cyp = (cx + 0.5) * stride, (cy + 0.5) * stride
        boxes.append(np.stack([cxp - dist[:, 0], cyp - dist[:, 1], cxp + dist[:, 2], cyp + dist[:, 3]], 1))
        scores.append(sc[keep])
        classes.append(best[keep])
    if not boxes:
        return np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    return (
        np.concatenate(boxes).astype(np.float32),
        np.concatenate(scores).astype(np.float32),
        np.concatenate(classes).astype(np.int64),
    )
