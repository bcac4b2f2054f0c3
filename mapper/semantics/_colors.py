"""Per-object colour for the Scene Model's colour attribute: from the fused map, else the frames.

The fused path (``fused_color``): the object's surface points (its Label Splats, else its association
voxel centres) are looked up in the TSDF volume (``TSDFFusion.color_at``: each voxel's colour is the
weighted mean of every view that saw it, so one view's shading or highlight is averaged away); the
voxels with weight are the samples, and ``scene_model.dominant_color`` takes their median in CIELAB and
names it from the documented table. A voxel holds the surface colour of what is *there*, so an object's
colour does not pick up the pixels of what stood in front of it in one frame.

The frame path (``ColorSampler``, used when the map offers no fused colour: a map without a TSDF, or an
object whose points lie in no fused voxel): each associated detection contributes up to ``per_view``
pixels of its eroded, depth-agreeing mask (evenly strided); an object keeps the newest ``capacity``
samples; a merge pools the two objects' samples.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from scene_model import ColorAttribute, dominant_color

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

MIN_FUSED_SAMPLES = 8  # fewer fused voxels with weight than this: the frames decide
MAX_FUSED_SAMPLES = 4096  # evenly strided over the object's points (the median does not need more)


class FusedColor(Protocol):
    """What the fused-colour path needs of the map: the TSDF's colour and weight at world points."""

    def color_at(self, points: F32) -> tuple[F32, F32]: ...


class ColorSampler:
    def __init__(self, per_view: int = 64, capacity: int = 512) -> None:
        self.per_view = per_view
        self.capacity = capacity
        self._samples: dict[int, deque[tuple[float, float, float]]] = {}

    def add_view(self, instance_id: int, color: npt.NDArray[np.uint8], mask: npt.NDArray[np.bool_]) -> None:
        """Sample the [H, W, 3] uint8 sRGB ``color`` under ``mask``."""
        px = color[mask]
        if px.shape[0] == 0:
            return
        step = max(1, px.shape[0] // self.per_view)
        picked = px[::step][: self.per_view].astype(np.float64) / 255.0
        dst = self._samples.setdefault(instance_id, deque(maxlen=self.capacity))
        dst.extend((float(r), float(g), float(b)) for r, g, b in picked)

    def merge(self, absorbed_id: int, survivor_id: int) -> None:
        src = self._samples.pop(absorbed_id, None)
        if src:
            self._samples.setdefault(survivor_id, deque(maxlen=self.capacity)).extend(src)

    def attribute(self, instance_id: int) -> ColorAttribute | None:
        s = self._samples.get(instance_id)
        return dominant_color(s) if s else None


def fused_color(fusion: FusedColor, points: F64) -> ColorAttribute | None:
    """The dominant colour of the fused voxels at ``points`` [N, 3] (world), or None when fewer than
    ``MIN_FUSED_SAMPLES`` of them carry weight."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] < MIN_FUSED_SAMPLES:
        return None
    step = max(1, pts.shape[0] // MAX_FUSED_SAMPLES)
    cols, w = fusion.color_at(pts[::step].astype(np.float32))
    good = cols[w > 0]
    if good.shape[0] < MIN_FUSED_SAMPLES:
        return None
    return dominant_color(good.astype(np.float64))


def fused_source(hooks: Any) -> FusedColor | None:
    """The TSDF behind the semantic mapper's hooks (``FusionHooks.fusion``) when it offers ``color_at``."""
    fusion = getattr(hooks, "fusion", None)
    return fusion if fusion is not None and callable(getattr(fusion, "color_at", None)) else None


def object_color(
    instance_id: int,
    sampler: ColorSampler | None,
    fusion: FusedColor | None,
    points: Callable[[int], F64] | None,
) -> ColorAttribute | None:
    """The colour attribute of one object: fused when the map has it, else from the frames' samples."""
    if fusion is not None and points is not None:
        got = fused_color(fusion, points(instance_id))
        if got is not None:
            return got
    return sampler.attribute(instance_id) if sampler is not None else None
