"""Distances and overlaps between axis-aligned boxes and points (map frame, metres, z up).

The bottom layer of the tools' geometry: it knows boxes, not scenes, so both the safety geometry
(``tools._geometry``) and the inventory's references (``tools._inventory``) build on it.
"""

from __future__ import annotations

import math

from scene_model import AABB

Vec = tuple[float, float, float]


def box_gap(a: AABB, b: AABB) -> float:
    """Euclidean gap between two boxes (0 when they touch or overlap)."""
    d2 = 0.0
    for i in range(3):
        g = max(0.0, a.min[i] - b.max[i], b.min[i] - a.max[i])
        d2 += g * g
    return math.sqrt(d2)


def point_box_distance(p: Vec | list[float], b: AABB) -> float:
    d2 = 0.0
    for i in range(3):
        g = max(0.0, b.min[i] - p[i], p[i] - b.max[i])
        d2 += g * g
    return math.sqrt(d2)


def dist(a: Vec | list[float], b: Vec | list[float]) -> float:
    return math.sqrt(sum((a[i] - b[i]) ** 2 for i in range(3)))


def footprint_overlap(a: AABB, b: AABB) -> float:
    """Overlap area of the xy footprints divided by the smaller footprint's area (0..1)."""
    ox = min(a.max[0], b.max[0]) - max(a.min[0], b.min[0])
    oy = min(a.max[1], b.max[1]) - max(a.min[1], b.min[1])
    if ox <= 0 or oy <= 0:
        return 0.0
    area_a = max((a.max[0] - a.min[0]) * (a.max[1] - a.min[1]), 1e-9)
    area_b = max((b.max[0] - b.min[0]) * (b.max[1] - b.min[1]), 1e-9)
    return (ox * oy) / min(area_a, area_b)


def footprint_distance(b: AABB, x: float, y: float) -> float:
    """Horizontal distance from (x, y) to the box footprint (0 inside)."""
    dx = max(0.0, b.min[0] - x, x - b.max[0])
    dy = max(0.0, b.min[1] - y, y - b.max[1])
    return math.hypot(dx, dy)
