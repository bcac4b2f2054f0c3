"""Gravity alignment: turn a dataset's world frame into the Scene Model's map frame (z up, floor z = 0).

Real recordings come in their own world frame: ICL-NUIM / Redwood (Open3D trajectories) and TUM are
camera-style, y down, with the floor wherever the first camera happened to be. The Scene Model expects
``map`` coordinates, metres, z up (gravity along -z), the floor the plane ``z = floor_z`` (``0`` here).

``estimate_gravity_alignment(dataset, config)`` looks at the first ``config.frames`` frames and finds
the dataset-frame "up" direction, in this order (``config.source = "auto"``):

1. ``imu``: the frames' accelerometer vector (``Frame.accel``, specific force in the camera frame, which
   points up at rest) rotated into the world by the camera poses and averaged;
2. ``floor``: a RANSAC plane fit to the back-projected depth of the sampled frames (planes within
   ``max_tilt_deg`` of the cameras' mean "up" only, so walls never win), the floor being the lowest
   well-supported horizontal plane;
3. ``camera``: the mean camera "up" (minus the image y axis) when no floor is found.

The floor height is then the fitted plane (``floor``), or the lowest well-supported height of the
back-projected points along "up" (``imu``/``camera``; their 2nd percentile when no height has
``min_inliers``), or the cameras' mean height minus
``camera_height`` when there is no depth at all. The returned ``GravityAlignment.T_world_dataset`` is a
rigid transform: "up" to +z, the floor to z = 0, yaw and x/y origin as ``config.yaw`` / ``config.origin``
say. ``AlignedDataset`` premultiplies every pose (frames and reference trajectory) by it;
``gravity_align(dataset)`` does both.

``gravity_align_reference`` is the slow per-candidate loop the vectorised RANSAC is checked against.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ._frame import F64, Frame, Intrinsics, PoseSample

Source = Literal["auto", "imu", "floor", "camera"]
Method = Literal["imu", "floor", "camera", "fixed", "none"]


class GravityAlignConfig(BaseModel):
    """How to estimate the world-from-dataset rotation and floor height (data: presets are instances)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["auto", "on", "off"] = Field(
        default="auto",
        description="auto: align real datasets, leave synthetic ones (already z up); on: always; off: never",
    )
    source: Source = Field(default="auto", description="auto = imu, else floor, else camera")
    frames: int = Field(default=60, gt=0, description="look at the first N frames")
    samples: int = Field(
        default=8, gt=0, description="frames (evenly spread over the first N) to back-project"
    )
    pixel_step: int = Field(default=8, gt=0, description="back-project every k-th pixel in x and y")
    max_depth: float = Field(default=6.0, gt=0, description="metres; farther depth is ignored")
    ransac_iterations: int = Field(default=400, gt=0)
    inlier_threshold: float = Field(default=0.015, gt=0, description="metres from the plane")
    min_inliers: int = Field(default=800, gt=0, description="fewer inliers = no floor found")
    max_tilt_deg: float = Field(
        default=30.0, gt=0, lt=90, description="floor candidates: normal within this of the cameras' up"
    )
    lower_plane_fraction: float = Field(
        default=0.25,
        gt=0,
        le=1,
        description="a parallel plane below the best one with this share of its support is the floor",
    )
    camera_height: float = Field(
        default=1.2, gt=0, description="no depth at all: the floor is this far below the mean camera"
    )
    yaw: Literal["minimal", "first_camera"] = Field(
        default="minimal",
        description="minimal: the smallest rotation taking up to +z; first_camera: camera 0 looks along +x",
    )
    origin: Literal["dataset", "first_camera"] = Field(
        default="first_camera", description="x/y origin: the dataset's, or camera 0 above (0, 0)"
    )
    seed: int = 0


class GravityAlignment(BaseModel):
    """An estimated (or given) ``T_world_dataset`` and how it was found."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    T_world_dataset: F64 = Field(description="[4, 4] rigid: map (z up, floor z = 0) <- dataset world")
    method: Method
    up_dataset: tuple[float, float, float] = Field(description="unit 'up' in the dataset's world frame")
    floor_height: float = Field(description="the floor's height along up_dataset, dataset frame, metres")
    floor_inliers: int = 0
    points: int = Field(default=0, description="back-projected points the fit saw")
    camera_tilt_deg: float = Field(
        default=float("nan"), description="angle between up_dataset and the cameras' mean up"
    )

    def transform(self, T: F64) -> F64:
        out: F64 = self.T_world_dataset @ T
        return out


# ---- geometry helpers -------------------------------------------------------------------------------
def _unit(v: F64) -> F64:
    n = float(np.linalg.norm(v))
    out: F64 = v / n if n > 0 else v
    return out


def rotation_between(a: F64, b: F64) -> F64:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (Rodrigues)."""
    a, b = _unit(np.asarray(a, np.float64)), _unit(np.asarray(b, np.float64))
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # 180 degrees: about any axis perpendicular to a
        axis = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        out: F64 = 2.0 * np.outer(axis, axis) - np.eye(3)
        return out
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=np.float64)
    R: F64 = np.eye(3) + vx + vx @ vx * ((1 - c) / (s * s))
    return R


def angle_deg(a: Sequence[float] | F64, b: Sequence[float] | F64) -> float:
    a_, b_ = _unit(np.asarray(a, np.float64)), _unit(np.asarray(b, np.float64))
    return math.degrees(math.acos(float(np.clip(np.dot(a_, b_), -1.0, 1.0))))


def backproject(frame: Frame, T_world_cam: F64, step: int, max_depth: float) -> F64:
    """World points ``[N, 3]`` of every ``step``-th valid depth pixel."""
    d = frame.depth[::step, ::step].astype(np.float64)
    K = frame.intrinsics
    v, u = np.mgrid[0 : frame.depth.shape[0] : step, 0 : frame.depth.shape[1] : step]
    ok = (d > 0) & (d < max_depth) & np.isfinite(d)
    z = d[ok]
    x = (u[ok] - K.cx) / K.fx * z
    y = (v[ok] - K.cy) / K.fy * z
    pc = np.stack([x, y, z], axis=1)
    out: F64 = pc @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return out


def _candidates(points: F64, iterations: int, rng: np.random.Generator) -> tuple[F64, F64]:
    """``iterations`` random 3-point planes: unit normals ``[I, 3]`` and offsets ``[I]`` (n.p = d)."""
    idx = rng.integers(0, len(points), size=(iterations, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), 0.0)
    d = np.einsum("ij,ij->i", n, p0)
    return n, d


def _orient(n: F64, d: F64, up: F64) -> tuple[F64, F64]:
    s = np.where(n @ up < 0, -1.0, 1.0)
    return n * s[:, None], d * s


def _ransac_up(points: F64, prior_up: F64, cfg: GravityAlignConfig) -> tuple[F64, int]:
    """The best horizontal plane's normal (oriented like ``prior_up``) and its inlier count; vectorised."""
    rng = np.random.default_rng(cfg.seed)
    n, d = _orient(*_candidates(points, cfg.ransac_iterations, rng), prior_up)
    horizontal = (n @ prior_up) >= math.cos(math.radians(cfg.max_tilt_deg))
    if not horizontal.any():
        return prior_up, 0
    n, d = n[horizontal], d[horizontal]
    counts = np.zeros(len(n), dtype=np.int64)
    chunk = max(1, 4_000_000 // max(1, len(points)))
    for s in range(0, len(n), chunk):
        dist = np.abs(points @ n[s : s + chunk].T - d[s : s + chunk])
        counts[s : s + chunk] = (dist < cfg.inlier_threshold).sum(axis=0)
    best = int(np.argmax(counts))
    return n[best], int(counts[best])


def _ransac_up_reference(points: F64, prior_up: F64, cfg: GravityAlignConfig) -> tuple[F64, int]:
    """The same as ``_ransac_up``, one candidate at a time (the slow reference)."""
    rng = np.random.default_rng(cfg.seed)
    n_all, d_all = _candidates(points, cfg.ransac_iterations, rng)
    cos_tilt = math.cos(math.radians(cfg.max_tilt_deg))
    best_n, best_count = prior_up, 0
    for n, d in zip(n_all, d_all, strict=True):
        if float(n @ prior_up) < 0:
            n, d = -n, -d
        if float(n @ prior_up) < cos_tilt:
            continue
        count = int(sum(1 for p in points if abs(float(p @ n) - d) < cfg.inlier_threshold))
        if count > best_count:
            best_n, best_count = n, count
    return best_n, best_count


def _refine(points: F64, up: F64, height: float, thr: float) -> tuple[F64, float, int]:
    """Least-squares plane (SVD) on the inliers of ``up . p = height``; returns (up, height, inliers)."""
    for _ in range(3):
        inl = points[np.abs(points @ up - height) < thr]
        if len(inl) < 3:
            break
        c = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
        n = vt[2] if float(vt[2] @ up) >= 0 else -vt[2]
        up, height = _unit(n), float(n @ c) / float(np.linalg.norm(n))
    count = int((np.abs(points @ up - height) < thr).sum())
    return up, height, count


def _lowest_supported(heights: F64, support: int, thr: float) -> float | None:
    """The lowest height (bins of ``2 * thr``) holding at least ``support`` points."""
    if len(heights) == 0:
        return None
    w = 2 * thr
    lo = float(heights.min())
    bins = np.floor((heights - lo) / w).astype(np.int64)
    counts = np.bincount(bins)
    # a bin and its upper neighbour together: a plane straddling a bin edge still counts
    pair = counts + np.concatenate([counts[1:], [0]])
    ok = np.nonzero(pair >= support)[0]
    if len(ok) == 0:
        return None
    b = int(ok[0])
    sel = (bins == b) | (bins == b + 1)
    return float(np.median(heights[sel]))


def _frame_indices(n: int, cfg: GravityAlignConfig) -> list[int]:
    m = min(n, cfg.frames)
    if m == 0:
        return []
    return sorted({int(x) for x in np.rint(np.linspace(0, m - 1, min(m, cfg.samples)))})


def _pose(frame: Frame, ref: dict[int, F64]) -> F64 | None:
    return frame.T_world_cam if frame.T_world_cam is not None else ref.get(frame.index)


def estimate_gravity_alignment(
    dataset: Any, config: GravityAlignConfig | None = None, *, reference: bool = False
) -> GravityAlignment:
    """``T_world_dataset`` for ``dataset`` from its first ``config.frames`` frames (see the module doc).

    Frames without a pose (and no reference-trajectory pose at their index) are ignored; with no pose at
    all the result is the identity (``method="none"``). ``reference=True`` runs the slow RANSAC loop."""
    cfg = config or GravityAlignConfig()
    ref_traj = dataset.reference_trajectory() if hasattr(dataset, "reference_trajectory") else None
    ref: dict[int, F64] = {i: p.T for i, p in enumerate(ref_traj or [])}
    poses: list[F64] = []
    points: list[F64] = []
    accel: list[F64] = []
    for i in _frame_indices(len(dataset), cfg):
        f = dataset[i]
        T = _pose(f, ref)
        if T is None:
            continue
        poses.append(T)
        points.append(backproject(f, T, cfg.pixel_step, cfg.max_depth))
        a = getattr(f, "accel", None)
        if a is not None and np.all(np.isfinite(a)) and float(np.linalg.norm(a)) > 1e-6:
            accel.append(T[:3, :3] @ _unit(np.asarray(a, np.float64)))
    if not poses:
        return GravityAlignment(
            T_world_dataset=np.eye(4), method="none", up_dataset=(0.0, 0.0, 1.0), floor_height=0.0
        )
    cam_up = _unit(-np.mean([T[:3, 1] for T in poses], axis=0))  # image y is down
    pts = np.concatenate(points) if points else np.zeros((0, 3))
    method: Method
    up: F64
    inliers = 0
    height: float | None = None
    if cfg.source in ("auto", "imu") and accel:
        method, up = "imu", _unit(np.mean(accel, axis=0))
    elif cfg.source in ("auto", "floor") and len(pts) >= max(3, cfg.min_inliers):
        fit = _ransac_up_reference if reference else _ransac_up
        n, count = fit(pts, cam_up, cfg)
        if count >= cfg.min_inliers:
            method, up = "floor", n
            up, height, inliers = _floor_plane(pts, n, count, cfg)
        else:
            method, up = "camera", cam_up
    else:
        method, up = "camera", cam_up
    if method != "floor" and len(pts):
        h = pts @ up
        height = _lowest_supported(h, cfg.min_inliers, cfg.inlier_threshold)
        if height is None:  # a tilted "up" smears the floor over many heights: its low percentile
            height = float(np.percentile(h, 2.0))
        if height is not None:
            inliers = int((np.abs(pts @ up - height) < cfg.inlier_threshold).sum())
    if height is None:
        height = float(np.mean([T[:3, 3] for T in poses], axis=0) @ up) - cfg.camera_height
    T = _compose(up, height, poses[0], cfg)
    return GravityAlignment(
        T_world_dataset=T,
        method=method,
        up_dataset=(float(up[0]), float(up[1]), float(up[2])),
        floor_height=float(height),
        floor_inliers=inliers,
        points=len(pts),
        camera_tilt_deg=angle_deg(up, cam_up),
    )


def _floor_plane(points: F64, n: F64, count: int, cfg: GravityAlignConfig) -> tuple[F64, float, int]:
    """The floor from the best horizontal RANSAC plane ``n`` (``count`` inliers): the lowest parallel
    plane with ``lower_plane_fraction`` of its support (a big table top is not the floor), refined."""
    h = points @ n
    best_h = float(np.median(h[np.abs(h - _mode_height(h, cfg.inlier_threshold)) < cfg.inlier_threshold]))
    support = max(cfg.min_inliers, int(cfg.lower_plane_fraction * count))
    low = _lowest_supported(h, support, cfg.inlier_threshold)
    height = best_h if low is None or low > best_h else low
    return _refine(points, n, height, cfg.inlier_threshold)


def _mode_height(h: F64, thr: float) -> float:
    """The most populated height bin's centre (bins of ``2 * thr``)."""
    lo = float(h.min())
    bins = np.floor((h - lo) / (2 * thr)).astype(np.int64)
    return lo + (int(np.argmax(np.bincount(bins))) + 0.5) * 2 * thr


def _compose(up: F64, height: float, T0: F64, cfg: GravityAlignConfig) -> F64:
    """The rigid ``T_world_dataset``: ``up`` to +z, the floor (``up . p = height``) to z = 0."""
    R = rotation_between(up, np.array([0.0, 0.0, 1.0]))
    if cfg.yaw == "first_camera":
        fwd = R @ T0[:3, 2]
        if math.hypot(fwd[0], fwd[1]) > 1e-6:
            a = -math.atan2(fwd[1], fwd[0])
            c, s = math.cos(a), math.sin(a)
            R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64) @ R
    T: F64 = np.eye(4)
    T[:3, :3] = R
    T[2, 3] = -height  # R @ p has z = up . p
    if cfg.origin == "first_camera":
        c0 = R @ T0[:3, 3]
        T[0, 3], T[1, 3] = -c0[0], -c0[1]
    return T


class AlignedDataset:
    """``inner`` with every pose (frames and reference trajectory) premultiplied by ``T_world_dataset``.

    Forwards ``name`` (suffixed ``_aligned``), ``intrinsics``, ``fps`` and other attributes, except a
    synthetic dataset's ``layout`` (it is in the old frame)."""

    def __init__(self, inner: Any, align: GravityAlignment | Any) -> None:
        self.inner = inner
        if isinstance(align, GravityAlignment):
            self.alignment = align
        else:
            T = np.asarray(align, np.float64)
            up = T[2, :3]  # the dataset direction that becomes +z
            self.alignment = GravityAlignment(
                T_world_dataset=T,
                method="fixed",
                up_dataset=(float(up[0]), float(up[1]), float(up[2])),
                floor_height=float(-T[2, 3]),
            )
        self.align: F64 = self.alignment.T_world_dataset
        self.name = f"{inner.name}_aligned"
        self.intrinsics: Intrinsics = inner.intrinsics
        self.fps = float(getattr(inner, "fps", 30.0) or 30.0)

    def __getattr__(self, name: str) -> Any:
        if name in ("layout", "inner") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def __len__(self) -> int:
        return len(self.inner)

    def __getitem__(self, index: int) -> Frame:
        f: Frame = self.inner[index]
        if f.T_world_cam is None:
            return f
        return f.model_copy(update={"T_world_cam": self.align @ f.T_world_cam})

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        ref = self.inner.reference_trajectory()
        if ref is None:
            return None
        return [p.model_copy(update={"T": self.align @ p.T}) for p in ref]


def is_synthetic(dataset: Any) -> bool:
    """Synthetic datasets carry their ground-truth ``layout`` and are already z up, floor at 0."""
    return hasattr(dataset, "layout")


def gravity_align(dataset: Any, config: GravityAlignConfig | None = None) -> Any:
    """``dataset`` in the Scene Model's frame: an ``AlignedDataset`` (its ``alignment`` says how), or
    ``dataset`` itself when ``config.mode`` is off, or auto on a synthetic / already aligned dataset."""
    cfg = config or GravityAlignConfig()
    if cfg.mode == "off" or isinstance(dataset, AlignedDataset):
        return dataset
    if cfg.mode == "auto" and is_synthetic(dataset):
        return dataset
    return AlignedDataset(dataset, estimate_gravity_alignment(dataset, cfg))
