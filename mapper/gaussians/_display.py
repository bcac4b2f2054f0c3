"""Display rendering of the Gaussians: no gradients, for a viewer that renders many frames of one model
(the remote-stereo host render). Same rules as ``render_tiled`` (EWA projection, 3-sigma boxes, alpha =
min(0.99, o * exp(power)), pairs with power > 0 or alpha < 1/255 skipped) with two display-only changes:

- what does not depend on the camera is prepared once per model (``DisplayModel``: the 3D covariances,
  view-independent colours when the SH degree is 0), and the projection is one fused numba kernel instead
  of some thirty torch operations over all Gaussians;
- compositing stops at a pixel once its transmittance falls below ``t_min`` (1e-4: the remaining
  Gaussians could change that pixel's colour by at most 1e-4), so an opaque wall costs its front layers.

``render_tiled`` (and ``render_dense_reference`` below it) is the slow reference: the tests compare both
on random and mapped scenes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
import torch
from pydantic import BaseModel, ConfigDict

from .._errors import RasterizerError
from ._numba_raster import TILE, _bin_tiles, _parallel
from ._rasterize import ALPHA_MAX, ALPHA_MIN, NEAR, Camera, GaussianParams, quat_to_rotmat
from ._sh import eval_sh

T_MIN = 1e-4
_AMIN = np.float32(ALPHA_MIN)
_AMAX = np.float32(ALPHA_MAX)


class DisplayModel(BaseModel):
    """The camera-independent part of a set of Gaussians, as float32 numpy arrays."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    means: np.ndarray  # [N, 3]
    cov3: np.ndarray  # [N, 6]: xx, xy, xz, yy, yz, zz
    opacity: np.ndarray  # [N]
    rgb: np.ndarray | None  # [N, 3] when the colour does not depend on the view (SH degree 0)
    sh: torch.Tensor  # [N, K, 3]: evaluated per view when ``rgb`` is None
    sh_degree: int

    @property
    def n(self) -> int:
        return int(self.means.shape[0])

    @classmethod
    def of(cls, g: GaussianParams) -> DisplayModel:
        g.check()
        with torch.no_grad():
            m = quat_to_rotmat(g.quats.float()) * g.scales.float()[:, None, :]
            c = m @ m.transpose(1, 2)
            cov3 = torch.stack([c[:, 0, 0], c[:, 0, 1], c[:, 0, 2], c[:, 1, 1], c[:, 1, 2], c[:, 2, 2]], 1)
            means = g.means.float()
            rgb = None
            if g.sh_degree == 0:
                rgb = _np(eval_sh(0, g.sh.float(), means).clamp(min=0.0))
        return cls(
            means=_np(means), cov3=_np(cov3), opacity=_np(g.opacities.float()), rgb=rgb,
            sh=g.sh.detach().float().cpu(), sh_degree=g.sh_degree,
        )  # fmt: skip


def _np(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)


@numba.njit(nogil=True, cache=True)
def _project(
    idx: np.ndarray,
    means: np.ndarray,
    cov3: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    K: np.ndarray,
    W: int,
    H: int,
    xy: np.ndarray,
    conic: np.ndarray,
    depth: np.ndarray,
    box: np.ndarray,
) -> None:
    """``project``'s arithmetic per Gaussian (float32 inputs, float64 inside); box x1 = -1: culled."""
    fx, fy, cx, cy = K[0], K[1], K[2], K[3]
    lim_x = 1.3 * (0.5 * W / fx)
    lim_y = 1.3 * (0.5 * H / fy)
    for k in range(idx.shape[0]):
        i = idx[k]
        mx, my, mz = means[i, 0], means[i, 1], means[i, 2]
        px = R[0, 0] * mx + R[0, 1] * my + R[0, 2] * mz + t[0]
        py = R[1, 0] * mx + R[1, 1] * my + R[1, 2] * mz + t[1]
        z = R[2, 0] * mx + R[2, 1] * my + R[2, 2] * mz + t[2]
        depth[i] = z
        box[i, 1] = -1
        if z <= NEAR:
            continue
        zs = z
        tx = min(max(px / zs, -lim_x - cx / fx), lim_x + (W - cx) / fx) * zs
        ty = min(max(py / zs, -lim_y - cy / fy), lim_y + (H - cy) / fy) * zs
        j00, j02 = fx / zs, -fx * tx / (zs * zs)
        j11, j12 = fy / zs, -fy * ty / (zs * zs)
        # JW = J @ R (2 x 3)
        a0 = j00 * R[0, 0] + j02 * R[2, 0]
        a1 = j00 * R[0, 1] + j02 * R[2, 1]
        a2 = j00 * R[0, 2] + j02 * R[2, 2]
        b0 = j11 * R[1, 0] + j12 * R[2, 0]
        b1 = j11 * R[1, 1] + j12 * R[2, 1]
        b2 = j11 * R[1, 2] + j12 * R[2, 2]
        sxx, sxy, sxz, syy, syz, szz = cov3[i, 0], cov3[i, 1], cov3[i, 2], cov3[i, 3], cov3[i, 4], cov3[i, 5]
        # cov3 @ JW^T, columns u (for row a) and v (for row b)
        u0 = sxx * a0 + sxy * a1 + sxz * a2
        u1 = sxy * a0 + syy * a1 + syz * a2
        u2 = sxz * a0 + syz * a1 + szz * a2
        v0 = sxx * b0 + sxy * b1 + sxz * b2
        v1 = sxy * b0 + syy * b1 + syz * b2
        v2 = sxz * b0 + syz * b1 + szz * b2
        a = a0 * u0 + a1 * u1 + a2 * u2 + 0.3
        b = a0 * v0 + a1 * v1 + a2 * v2
        c = b0 * v0 + b1 * v1 + b2 * v2 + 0.3
        det = max(a * c - b * b, 1e-12)
        mid = 0.5 * (a + c)
        r = math.ceil(3.0 * math.sqrt(mid + math.sqrt(max(mid * mid - det, 0.1))))
        x = fx * px / zs + cx
        y = fy * py / zs + cy
        if x + r < 0 or x - r > W - 1 or y + r < 0 or y - r > H - 1:
            continue
        xy[i, 0], xy[i, 1] = x, y
        conic[i, 0], conic[i, 1], conic[i, 2] = c / det, -b / det, a / det
        box[i, 0] = min(max(math.floor(x - r), 0), W - 1)
        box[i, 1] = min(max(math.floor(x + r), 0), W - 1)
        box[i, 2] = min(max(math.floor(y - r), 0), H - 1)
        box[i, 3] = min(max(math.floor(y + r), 0), H - 1)


@numba.njit(nogil=True, cache=True)
def _composite(
    tiles: np.ndarray,
    start: np.ndarray,
    ids: np.ndarray,
    box: np.ndarray,
    xy: np.ndarray,
    conic: np.ndarray,
    opacity: np.ndarray,
    rgb: np.ndarray,
    bg: np.ndarray,
    H: int,
    W: int,
    tw: int,
    t_min: float,
    out: np.ndarray,
) -> None:
    for t in tiles:
        ty0, tx0 = (t // tw) * TILE, (t % tw) * TILE
        ty1, tx1 = min(H, ty0 + TILE) - 1, min(W, tx0 + TILE) - 1
        T = np.ones((TILE, TILE), np.float32)
        acc = np.zeros((TILE, TILE, 3), np.float32)
        live = (ty1 - ty0 + 1) * (tx1 - tx0 + 1)  # pixels still above t_min
        for e in range(start[t], start[t + 1]):
            if live == 0:
                break
            g = ids[e]
            bx0, bx1 = max(box[g, 0], tx0), min(box[g, 1], tx1)
            by0, by1 = max(box[g, 2], ty0), min(box[g, 3], ty1)
            gx, gy = xy[g, 0], xy[g, 1]
            ca, cb, cc, o = conic[g, 0], conic[g, 1], conic[g, 2], opacity[g]
            if o < _AMIN:
                continue
            p_min = np.float32(math.log(_AMIN / o))  # power below this: alpha < 1/255, no exp needed
            for py in range(by0, by1 + 1):
                dy = np.float32(py) - gy
                for px in range(bx0, bx1 + 1):
                    ly, lx = py - ty0, px - tx0
                    tt = T[ly, lx]
                    if tt < t_min:
                        continue
                    dx = np.float32(px) - gx
                    power = np.float32(-0.5) * (ca * dx * dx + cc * dy * dy) - cb * dx * dy
                    if power > 0 or power < p_min:
                        continue
                    alpha = min(_AMAX, o * np.exp(power))
                    if alpha < _AMIN:
                        continue
                    w = alpha * tt
                    acc[ly, lx, 0] += w * rgb[g, 0]
                    acc[ly, lx, 1] += w * rgb[g, 1]
                    acc[ly, lx, 2] += w * rgb[g, 2]
                    tt *= 1.0 - alpha
                    T[ly, lx] = tt
                    if tt < t_min:
                        live -= 1
        for py in range(ty0, ty1 + 1):
            for px in range(tx0, tx1 + 1):
                ly, lx = py - ty0, px - tx0
                tt = T[ly, lx]
                for ch in range(3):
                    v = acc[ly, lx, ch] + tt * bg[py, px, ch]
                    out[py, px, ch] = min(255.0, max(0.0, v * 255.0 + 0.5))


def render_display(
    model: DisplayModel,
    cam: Camera,
    background: np.ndarray | None = None,
    t_min: float = T_MIN,
    threads: int = 0,
    rgb: np.ndarray | None = None,
    between: Callable[[], None] | None = None,
    chunks: int = 1,
    project_chunk: int | None = None,
) -> np.ndarray:
    """One view of ``model`` as an ``[H, W, 3]`` uint8 image (``background`` [H, W, 3] float in [0, 1];
    ``rgb`` [N, 3] float32: colours that replace the model's, e.g. highlighted objects). The tiles are
    composited in ``chunks`` rounds (rows of tiles, top to bottom) with ``between()`` called before each:
    a caller that must step aside for other work (the remote-stereo eyes for the mapper) waits there.
    ``project_chunk``: the Gaussians are projected in slices of at most this many, ``between()`` before
    each slice too (the same image: each Gaussian's projection is its own)."""
    K = cam.K
    H, W = K.height, K.width
    if background is None:
        background = np.zeros((H, W, 3), np.float32)
    if background.shape != (H, W, 3):
        raise RasterizerError(f"background: expected shape {(H, W, 3)}, got {background.shape}")
    T = cam.T_cam_world.detach().cpu().double().numpy()
    if T.shape != (4, 4):
        raise RasterizerError(f"T_cam_world: expected shape (4, 4), got {T.shape}")
    n = model.n
    xy = np.zeros((n, 2), np.float32)
    conic = np.zeros((n, 3), np.float32)
    depth = np.zeros(n, np.float32)
    box = np.zeros((n, 4), np.int64)
    if project_chunk is not None and project_chunk < 1:
        raise RasterizerError(f"project_chunk: must be >= 1, got {project_chunk}")
    if n:
        R, t = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
        kv = np.array([K.fx, K.fy, K.cx, K.cy], np.float64)
        args = (model.means, model.cov3, R, t, kv, W, H, xy, conic, depth, box)
        if project_chunk is None:
            _parallel(_project, n, args, threads)  # index slices, GIL-free
        else:
            for a in range(0, n, project_chunk):
                if between is not None:
                    between()
                _parallel(_project, np.arange(a, min(n, a + project_chunk), dtype=np.int64), args, threads)
    if rgb is not None and rgb.shape != (n, 3):
        raise RasterizerError(f"rgb: expected shape {(n, 3)}, got {rgb.shape}")
    rgb = model.rgb if rgb is None else np.ascontiguousarray(rgb, dtype=np.float32)
    if rgb is None:
        cam_pos = -T[:3, :3].T @ T[:3, 3]
        dirs = torch.from_numpy(model.means) - torch.from_numpy(cam_pos.astype(np.float32))
        dirs = dirs / dirs.norm(dim=1, keepdim=True).clamp(min=1e-9)
        rgb = _np(eval_sh(model.sh_degree, model.sh, dirs).clamp(min=0.0))
    on = np.nonzero(box[:, 1] >= 0)[0]
    order = on[np.argsort(depth[on], kind="stable")]
    tw, th = (W + TILE - 1) // TILE, (H + TILE - 1) // TILE
    start, ids = _bin_tiles(
        order, box[:, 0].copy(), box[:, 1].copy(), box[:, 2].copy(), box[:, 3].copy(), tw, th
    )
    out = np.empty((H, W, 3), np.uint8)
    bg = np.ascontiguousarray(background, dtype=np.float32)
    if chunks < 1:
        raise RasterizerError(f"chunks: must be >= 1, got {chunks}")
    cargs = (start, ids, box, xy, conic, model.opacity, rgb, bg, H, W, tw, np.float32(t_min), out)
    for part in np.array_split(np.arange(tw * th, dtype=np.int64), min(chunks, tw * th)):
        if between is not None:
            between()
        _parallel(_composite, part, cargs, threads)
    return out
