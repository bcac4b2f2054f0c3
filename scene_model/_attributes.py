"""Object attributes measured from the map: dominant colour, size and support.

Colour: the object's fused colour samples (sRGB in [0, 1], from the TSDF voxels or the Gaussians of
the object) are converted to CIELAB (D65); the per-channel median is robust to shading and specular
highlights; the name is the nearest entry of ``COLOR_TABLE`` by CIE76 distance, with achromatic names
(black, grey, white) chosen by lightness when the chroma is low. Confidence combines the margin to the
second-nearest name and the fraction of samples whose own nearest name agrees.

Size: the box extent, height, footprint area and volume; the size class compares the volume with the
median volume of the objects of the same label in the snapshot (< 0.6x small, > 1.6x large).

Support: the object it rests on (its bottom within 12 cm of the other's top, the nearest such top,
footprints overlapping by at least a third of its own), else the floor (bottom within 15 cm of ``floor_z``), else unknown.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from statistics import median
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

Unit = float
RGB = tuple[float, float, float]

# name -> a representative sRGB value in [0, 1] (the documented colour-name table)
COLOR_TABLE: dict[str, RGB] = {
    "black": (0.08, 0.08, 0.08),
    "grey": (0.5, 0.5, 0.5),
    "white": (0.93, 0.93, 0.93),
    "red": (0.78, 0.12, 0.12),
    "orange": (0.95, 0.5, 0.1),
    "yellow": (0.95, 0.85, 0.15),
    "green": (0.2, 0.6, 0.2),
    "blue": (0.15, 0.3, 0.8),
    "purple": (0.5, 0.2, 0.6),
    "pink": (0.95, 0.55, 0.7),
    "brown": (0.5, 0.32, 0.18),
}
COLOR_NAMES: tuple[str, ...] = tuple(COLOR_TABLE)
_ACHROMATIC_CHROMA = 12.0  # CIELAB chroma below which a colour is black / grey / white
_TINT_PENALTY = 25.0  # CIE76 units added to a chromatic name for a grey sample (and vice versa)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ColorAttribute(_Frozen):
    """The dominant colour: a name from ``COLOR_TABLE``, the median colour and a confidence."""

    name: str = Field(min_length=1)
    rgb: tuple[float, float, float] = Field(description="median colour, sRGB in [0, 1]")
    lab: tuple[float, float, float] = Field(description="median colour, CIELAB (D65)")
    confidence: float = Field(ge=0.0, le=1.0)
    samples: int = Field(default=0, ge=0, description="colour samples the median was taken over")


class SizeAttribute(_Frozen):
    extent: tuple[float, float, float] = Field(description="box side lengths x, y, z (metres)")
    height: float = Field(ge=0.0, description="top above the floor (metres)")
    footprint_m2: float = Field(ge=0.0)
    volume_m3: float = Field(ge=0.0)
    size_class: Literal["small", "medium", "large"] = "medium"


class SupportAttribute(_Frozen):
    kind: Literal["floor", "object", "unknown"]
    object_id: int | None = Field(default=None, ge=0, description="the supporting object when kind=object")


class ObjectAttributes(_Frozen):
    color: ColorAttribute | None = None
    size: SizeAttribute | None = None
    support: SupportAttribute | None = None


# -- colour ------------------------------------------------------------------------------------
def _lin(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def linear_to_srgb(c: float) -> float:
    c = min(1.0, max(0.0, c))
    return 12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055


def srgb_to_lab(rgb: Sequence[float]) -> tuple[float, float, float]:
    """sRGB in [0, 1] -> CIELAB (D65 white)."""
    r, g, b = (_lin(min(1.0, max(0.0, float(v)))) for v in rgb[:3])
    x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047
    y = 0.2126 * r + 0.7152 * g + 0.0722 * b
    z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883

    def f(t: float) -> float:
        return t ** (1 / 3) if t > 0.008856 else 7.787 * t + 16 / 116

    fx, fy, fz = f(x), f(y), f(z)
    return (116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz))


def lab_to_srgb(lab: Sequence[float]) -> tuple[float, float, float]:
    lum, a, b = lab
    fy = (lum + 16) / 116
    fx, fz = fy + a / 500, fy - b / 200

    def finv(t: float) -> float:
        return t**3 if t**3 > 0.008856 else (t - 16 / 116) / 7.787

    x, y, z = 0.95047 * finv(fx), finv(fy), 1.08883 * finv(fz)
    r = 3.2406 * x - 1.5372 * y - 0.4986 * z
    g = -0.9689 * x + 1.8758 * y + 0.0415 * z
    bl = 0.0557 * x - 0.2040 * y + 1.0570 * z
    return (round(linear_to_srgb(r), 4), round(linear_to_srgb(g), 4), round(linear_to_srgb(bl), 4))


_TABLE_LAB = {name: srgb_to_lab(rgb) for name, rgb in COLOR_TABLE.items()}


def _ranked_names(lab: Sequence[float]) -> list[tuple[float, str]]:
    chroma = math.hypot(lab[1], lab[2])
    out = []
    for name, ref in _TABLE_LAB.items():
        ref_chroma = math.hypot(ref[1], ref[2])
        d = math.dist(lab, ref)
        achromatic = ref_chroma < _ACHROMATIC_CHROMA
        if chroma < _ACHROMATIC_CHROMA and not achromatic:
            d += _TINT_PENALTY  # a grey sample is not "blue" because of a slight tint
        elif chroma >= _ACHROMATIC_CHROMA * 2 and achromatic:
            d += _TINT_PENALTY
        out.append((d, name))
    out.sort()
    return out


def color_name(lab: Sequence[float]) -> str:
    """The nearest colour name of a CIELAB value."""
    return _ranked_names(lab)[0][1]


def _attribute(med: tuple[float, float, float], agree: float, samples: int) -> ColorAttribute:
    """The attribute of a median CIELAB colour whose name ``agree`` of the ``samples`` share."""
    ranked = _ranked_names(med)
    name = ranked[0][1]
    margin = 1.0 if len(ranked) < 2 else min(1.0, (ranked[1][0] - ranked[0][0]) / max(ranked[1][0], 1e-6) * 2)
    conf = round(max(0.0, min(1.0, 0.5 * margin + 0.5 * agree)), 4)
    return ColorAttribute(
        name=name,
        rgb=lab_to_srgb(med),
        lab=(round(med[0], 3), round(med[1], 3), round(med[2], 3)),
        confidence=conf,
        samples=samples,
    )


def dominant_color_reference(samples: Iterable[Sequence[float]]) -> ColorAttribute | None:
    """The slow, readable oracle of ``dominant_color``: one sample at a time."""
    labs = [srgb_to_lab(s) for s in samples]
    if not labs:
        return None
    med = (median(v[0] for v in labs), median(v[1] for v in labs), median(v[2] for v in labs))
    name = _ranked_names(med)[0][1]
    agree = sum(1 for v in labs if color_name(v) == name) / len(labs)
    return _attribute(med, agree, len(labs))


F64 = npt.NDArray[np.float64]
_NAMES_SORTED = tuple(sorted(_TABLE_LAB))  # argmin's first-of-ties = the reference's sort by (d, name)
_REF_LAB = np.array([_TABLE_LAB[n] for n in _NAMES_SORTED], np.float64)  # [K, 3]
_REF_ACHROMATIC = np.hypot(_REF_LAB[:, 1], _REF_LAB[:, 2]) < _ACHROMATIC_CHROMA  # [K]


def _lab_array(rgb: F64) -> F64:
    """``srgb_to_lab`` over ``[N, 3]`` sRGB in [0, 1] (clipped) -> ``[N, 3]`` CIELAB."""
    c = np.clip(rgb, 0.0, 1.0)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    r, g, b = lin[:, 0], lin[:, 1], lin[:, 2]
    xyz = (
        (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047,
        0.2126 * r + 0.7152 * g + 0.0722 * b,
        (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883,
    )
    fx, fy, fz = (np.where(t > 0.008856, t ** (1 / 3), 7.787 * t + 16 / 116) for t in xyz)
    out: F64 = np.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)], axis=1)
    return out


def _name_index(lab: F64) -> npt.NDArray[np.intp]:
    """``color_name`` over ``[N, 3]`` CIELAB: the index into ``_NAMES_SORTED`` of each one's name."""
    d = np.sqrt(((lab[:, None, :] - _REF_LAB[None, :, :]) ** 2).sum(axis=2))  # [N, K]
    chroma = np.hypot(lab[:, 1], lab[:, 2])[:, None]
    tint = ((chroma < _ACHROMATIC_CHROMA) & ~_REF_ACHROMATIC[None, :]) | (
        (chroma >= _ACHROMATIC_CHROMA * 2) & _REF_ACHROMATIC[None, :]
    )
    out: npt.NDArray[np.intp] = np.argmin(d + np.where(tint, _TINT_PENALTY, 0.0), axis=1)
    return out


def dominant_color(samples: Iterable[Sequence[float]] | F64) -> ColorAttribute | None:
    """The dominant colour of an object's sRGB samples (``[N, 3]`` or an iterable of triples in [0, 1]):
    their median in CIELAB, named from ``COLOR_TABLE``; None without samples. Vectorised: the same
    rule as ``dominant_color_reference`` (tested equal), thousands of samples in a millisecond."""
    rgb = np.asarray(samples if isinstance(samples, np.ndarray) else list(samples), np.float64)
    if rgb.size == 0:
        return None
    lab = _lab_array(rgb[:, :3] if rgb.ndim == 2 else rgb.reshape(-1, 3))
    m = np.median(lab, axis=0)
    med = (float(m[0]), float(m[1]), float(m[2]))
    name = _ranked_names(med)[0][1]
    agree = float(np.count_nonzero(_name_index(lab) == _NAMES_SORTED.index(name))) / lab.shape[0]
    return _attribute(med, agree, int(lab.shape[0]))


def named_color(name: str, rgb: Sequence[float], confidence: float = 1.0) -> ColorAttribute:
    """A colour attribute given by name (ground-truth layouts): ``rgb`` sRGB in [0, 1]."""
    lab = srgb_to_lab(rgb)
    return ColorAttribute(
        name=name,
        rgb=(round(float(rgb[0]), 4), round(float(rgb[1]), 4), round(float(rgb[2]), 4)),
        lab=(round(lab[0], 3), round(lab[1], 3), round(lab[2], 3)),
        confidence=confidence,
        samples=0,
    )


# -- size and support --------------------------------------------------------------------------
Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # (min, max)


def size_attribute(box: Box, floor_z: float, label_volumes: Sequence[float] = ()) -> SizeAttribute:
    lo, hi = box
    ext = (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    vol = ext[0] * ext[1] * ext[2]
    cls: Literal["small", "medium", "large"] = "medium"
    others = [v for v in label_volumes if v > 0]
    if len(others) >= 2:
        med = median(others)
        if vol < 0.6 * med:
            cls = "small"
        elif vol > 1.6 * med:
            cls = "large"
    return SizeAttribute(
        extent=(round(ext[0], 4), round(ext[1], 4), round(ext[2], 4)),
        height=round(max(0.0, hi[2] - floor_z), 4),
        footprint_m2=round(ext[0] * ext[1], 4),
        volume_m3=round(vol, 5),
        size_class=cls,
    )


def support_of(index: int, boxes: Sequence[Box], ids: Sequence[int], floor_z: float) -> SupportAttribute:
    """What ``boxes[index]`` rests on: the box below it, overlapping it, whose top is nearest its bottom
    (a book beside the vase on the same table reaches higher but is not what the vase stands on), else
    the floor."""
    lo, hi = boxes[index]
    area = max(1e-9, (hi[0] - lo[0]) * (hi[1] - lo[1]))
    best: tuple[float, int] | None = None
    for j, (blo, bhi) in enumerate(boxes):
        if j == index or bhi[2] > lo[2] + 0.12 or abs(lo[2] - bhi[2]) > 0.12:
            continue
        if (bhi[2] - blo[2]) * 0.5 + blo[2] >= (lo[2] + hi[2]) / 2:
            continue
        ox = max(0.0, min(hi[0], bhi[0]) - max(lo[0], blo[0]))
        oy = max(0.0, min(hi[1], bhi[1]) - max(lo[1], blo[1]))
        if ox * oy / area < 0.33:
            continue
        gap = abs(lo[2] - bhi[2])  # the base whose top meets the bottom: not a neighbour on the same base
        if best is None or gap < best[0]:
            best = (gap, ids[j])
    if best is not None and lo[2] - floor_z > 0.1:
        return SupportAttribute(kind="object", object_id=best[1])
    if abs(lo[2] - floor_z) < 0.15:
        return SupportAttribute(kind="floor")
    if best is not None:
        return SupportAttribute(kind="object", object_id=best[1])
    return SupportAttribute(kind="unknown")


def geometric_attributes(
    labels: Sequence[str], boxes: Sequence[Box], ids: Sequence[int], floor_z: float
) -> list[tuple[SizeAttribute, SupportAttribute]]:
    """Size (relative to the same label's objects) and support of every box."""
    vols: dict[str, list[float]] = {}
    for lab, (lo, hi) in zip(labels, boxes, strict=True):
        vols.setdefault(lab, []).append((hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]))
    return [
        (size_attribute(boxes[i], floor_z, vols[labels[i]]), support_of(i, boxes, ids, floor_z))
        for i in range(len(boxes))
    ]
