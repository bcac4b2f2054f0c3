"""Per-object rendering quality: PSNR of rendered against observed pixels inside the object's mask,
accumulated over its ``window`` most recent views (``scene_model.ObjectQuality``)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt

from scene_model import ObjectQuality

from ._errors import SemanticsInputError

U8 = npt.NDArray[np.uint8]


def masked_sse(rendered: U8, observed: U8, mask: npt.NDArray[np.bool_]) -> tuple[float, int]:
    """Sum of squared errors (colours in [0, 1], summed over channels) and pixel count inside ``mask``."""
    if rendered.shape != observed.shape or rendered.ndim != 3:
        raise SemanticsInputError(
            "rendered", f"shape {rendered.shape} differs from observed {observed.shape}"
        )
    if mask.shape != rendered.shape[:2]:
        raise SemanticsInputError("mask", f"shape {mask.shape} differs from image {rendered.shape[:2]}")
    r = rendered[mask].astype(np.float64) / 255.0
    o = observed[mask].astype(np.float64) / 255.0
    return float(((r - o) ** 2).sum()), int(mask.sum())


def psnr_from_sse(sse: float, pixels: int, channels: int = 3) -> float | None:
    if pixels <= 0:
        return None
    mse = sse / (pixels * channels)
    return 99.0 if mse <= 1e-10 else 10.0 * math.log10(1.0 / mse)


class QualityTracker:
    """Rolling per-instance PSNR over recent views."""

    def __init__(self, window: int = 8) -> None:
        if window < 1:
            raise SemanticsInputError("window", f"must be >= 1, got {window}")
        self.window = window
        self._views: dict[int, deque[tuple[float, int, float]]] = {}

    def add_view(
        self, instance_id: int, rendered: U8, observed: U8, mask: npt.NDArray[np.bool_], timestamp: float
    ) -> None:
        sse, n = masked_sse(rendered, observed, mask)
        if n == 0:
            return
        self._views.setdefault(instance_id, deque(maxlen=self.window)).append((sse, n, timestamp))

    def merge(self, absorbed_id: int, survivor_id: int) -> None:
        views = self._views.pop(absorbed_id, None)
        if views:
            dst = self._views.setdefault(survivor_id, deque(maxlen=self.window))
            for v in sorted([*dst, *views], key=lambda x: x[2])[-self.window :]:
                dst.append(v)

    def quality(self, instance_id: int) -> ObjectQuality:
        views = self._views.get(instance_id)
        if not views:
            return ObjectQuality()
        sse = sum(v[0] for v in views)
        n = sum(v[1] for v in views)
        return ObjectQuality(
            psnr_db=psnr_from_sse(sse, n), views=len(views), pixels=n, last_observed=max(v[2] for v in views)
        )
