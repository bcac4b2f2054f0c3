"""Shared helpers of the semantics tests (a plain module: conftest names collide across folders)."""

from __future__ import annotations

import numpy as np

KEY_COLORS = {"red box": (200, 30, 30), "blue box": (30, 30, 200)}


def key_image(h: int = 48, w: int = 64) -> np.ndarray:
    img = np.full((h, w, 3), 120, np.uint8)
    img[5:20, 5:25] = KEY_COLORS["red box"]
    img[25:45, 30:60] = KEY_COLORS["blue box"]
    img[30:40, 2:12] = KEY_COLORS["red box"]
    return img
