"""Image metrics: PSNR and SSIM (Gaussian window 11, sigma 1.5, as Wang et al. 2004), with a slow
per-window SSIM reference for the tests."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

from .datasets._frame import F32

C1 = 0.01**2
C2 = 0.03**2


def psnr(a: F32, b: F32, mask: np.ndarray | None = None) -> float:
    """PSNR in dB of images in [0, 1] (over ``mask`` pixels when given)."""
    d = (np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2
    if mask is not None:
        d = d[mask]
    mse = float(d.mean()) if d.size else 0.0
    return float("inf") if mse == 0 else float(10 * np.log10(1.0 / mse))


def _blur(img: np.ndarray) -> np.ndarray:
    out: np.ndarray = gaussian_filter(img, 1.5, truncate=3.5, mode="reflect")
    return out


def ssim(a: F32, b: F32) -> float:
    """Mean SSIM of [H, W, 3] images in [0, 1], averaged over channels (filters truncated at 3.5 sigma)."""
    out = []
    for ch in range(a.shape[2]):
        x = np.asarray(a[..., ch], np.float64)
        y = np.asarray(b[..., ch], np.float64)
        mx, my = _blur(x), _blur(y)
        sxx = _blur(x * x) - mx * mx
        syy = _blur(y * y) - my * my
        sxy = _blur(x * y) - mx * my
        s = ((2 * mx * my + C1) * (2 * sxy + C2)) / ((mx * mx + my * my + C1) * (sxx + syy + C2))
        out.append(float(s.mean()))
    return float(np.mean(out))


def ssim_reference(a: F32, b: F32) -> float:
    """The same SSIM computed window by window with an explicit 11x11 Gaussian kernel (slow oracle)."""
    r = 5
    g1 = np.exp(-0.5 * (np.arange(-r, r + 1) / 1.5) ** 2)
    k = np.outer(g1, g1)
    k /= k.sum()
    vals = []
    for ch in range(a.shape[2]):
        x = np.pad(np.asarray(a[..., ch], np.float64), r, mode="symmetric")
        y = np.pad(np.asarray(b[..., ch], np.float64), r, mode="symmetric")
        H, W = a.shape[:2]
        s = np.zeros((H, W))
        for i in range(H):
            for j in range(W):
                wx, wy = x[i : i + 2 * r + 1, j : j + 2 * r + 1], y[i : i + 2 * r + 1, j : j + 2 * r + 1]
                mx, my = (k * wx).sum(), (k * wy).sum()
                sxx = (k * wx * wx).sum() - mx * mx
                syy = (k * wy * wy).sum() - my * my
                sxy = (k * wx * wy).sum() - mx * my
                s[i, j] = ((2 * mx * my + C1) * (2 * sxy + C2)) / (
                    (mx * mx + my * my + C1) * (sxx + syy + C2)
                )
        vals.append(s.mean())
    return float(np.mean(vals))
