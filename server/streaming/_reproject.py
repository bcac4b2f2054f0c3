"""Late-frame reprojection for remote stereo (what ``server/client/stereo.js`` does in the page, here for
its tests and the benchmark): a frame rendered from an older head pose is warped to the current one by
the rotation between them (translation ignored, as asynchronous timewarp does). The exact map between
the two views is the homography ``K R K^-1``; the page's 2D canvas takes an affine transform, so both
sides use that homography linearised at the image centre.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

GL_TO_CV = np.diag([1.0, -1.0, -1.0])


def _rotation_cv(matrix: list[float]) -> np.ndarray:
    """The OpenCV-axes rotation (x right, y down, z forward) of a column-major GL camera -> map matrix."""
    m = np.asarray(matrix, float).reshape(4, 4).T
    r: np.ndarray = m[:3, :3] @ GL_TO_CV
    return r


def focal_px(fov_y_deg: float, height: int) -> float:
    return 0.5 * height / math.tan(math.radians(fov_y_deg) / 2)


def warp_affine(frame_matrix: list[float], now_matrix: list[float], f: float, w: int, h: int) -> np.ndarray:
    """2 x 3 affine from the frame's pixels to the current view's (``dst = A @ [x, y, 1]``)."""
    N = _rotation_cv(now_matrix).T @ _rotation_cv(frame_matrix)  # frame camera -> current camera
    cx, cy = (w - 1) / 2, (h - 1) / 2

    def to_now(u: float, v: float) -> np.ndarray:
        d = N @ np.array([(u - cx) / f, (v - cy) / f, 1.0])
        return np.array([cx + f * d[0] / d[2], cy + f * d[1] / d[2]])

    o, ex, ey = to_now(cx, cy), to_now(cx + 1, cy), to_now(cx, cy + 1)
    a, c = ex - o, ey - o
    return np.array([[a[0], c[0], o[0] - a[0] * cx - c[0] * cy], [a[1], c[1], o[1] - a[1] * cx - c[1] * cy]])


def reproject(
    img: np.ndarray, frame_matrix: list[float], now_matrix: list[float], fov_y_deg: float
) -> np.ndarray:
    """``img`` (rendered from ``frame_matrix``) as seen from ``now_matrix``; uncovered pixels black."""
    h, w = img.shape[:2]
    A = warp_affine(frame_matrix, now_matrix, focal_px(fov_y_deg, h), w, h)
    return cv2.warpAffine(img, A, (w, h), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))
