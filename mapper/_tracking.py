"""Inline visual trackers (depth gives the 3D side of every 2D-3D match):

- ``KLTTracker`` (default): corners detected only at keyframes, followed frame to frame by pyramidal
  Lucas-Kanade with a forward-backward check, pose by PnP (refined from the previous pose, outliers dropped
  by reprojection error) against the points' world positions; ORB relocalisation when it loses track;
- ``ORBTracker``: ORB + BF-Hamming + ``solvePnPRansac`` against the current keyframe, the previous frame and
  the nearest keyframes;
- ``OdometryTracker``: Open3D's multi-scale RGB-D odometry."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
import open3d as o3d
import open3d.core as o3c
from pydantic import BaseModel, ConfigDict, Field

from .datasets._frame import F32, F64, U8, Intrinsics


class TrackerConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    method: Literal["klt", "orb", "odometry"] = "klt"
    features: int = Field(default=1000, gt=0)
    image_scale: float = Field(default=0.5, gt=0, le=1, description="ORB runs on the image resized by this")
    cross_check: bool = False
    max_hamming: int = Field(default=64, gt=0, description="reject matches with a larger descriptor distance")
    ransac_reproj_px: float = Field(default=1.5, gt=0)
    ransac_iterations: int = Field(default=100, gt=0)
    min_inliers: int = Field(default=30, gt=3)
    keyframe_every: int = Field(default=30, gt=0, description="frames between keyframes at most")
    keyframe_min_overlap: float = Field(
        default=0.2, gt=0, le=1, description="new keyframe when inliers / keyframe features drop below"
    )
    keyframes_kept: int = Field(default=60, gt=0)
    fallback_keyframes: int = Field(default=3, gt=0, description="nearest keyframes tried when lost")
    depth_min: float = 0.1
    depth_max: float = 5.0
    depth_edge: float = Field(
        default=0.0, ge=0, description="drop keypoints whose 5x5 depth range exceeds this"
    )
    # KLT tracker (method="klt"); pixel sizes are at the tracking scale (image_scale)
    klt_features: int = Field(default=400, gt=0, description="corners kept per keyframe (Shi-Tomasi)")
    klt_min_distance: float = Field(default=8.0, gt=0, description="px between corners")
    klt_quality: float = Field(default=0.01, gt=0, lt=1)
    klt_window: int = Field(default=11, ge=5, description="LK window side, px")
    klt_levels: int = Field(default=3, ge=0, description="LK pyramid levels above the base")
    klt_fb_px: float = Field(
        default=1.0, ge=0, description="max forward-backward LK error, px (0: no backward pass)"
    )
    klt_iterations: int = Field(default=20, gt=0, description="LK iterations per level at most")
    klt_reproj_px: float = Field(default=2.0, gt=0, description="PnP inlier threshold, full-resolution px")
    klt_keyframe_ratio: float = Field(
        default=0.6, gt=0, le=1, description="new keyframe when inliers drop below this x the keyframe's"
    )
    klt_min_tracked: int = Field(default=120, gt=3, description="new keyframe when inliers drop below")


@dataclass
class _View:
    """Features of one frame with their world points (NaN where depth is missing)."""

    T_world_cam: F64
    kps: F32  # [N, 2] pixel coordinates
    desc: U8  # [N, 32]
    xyz_world: F32  # [N, 3]
    index: int = 0


@dataclass
class TrackResult:
    T_world_cam: F64 | None
    inliers: int = 0
    matches: int = 0
    reference: str = "previous"
    ok: bool = False


@dataclass
class _State:
    last: _View | None = None
    keyframes: list[_View] = field(default_factory=list)
    since_keyframe: int = 0


def _stable_depth(depth: F32, edge: float) -> F32:
    """Depth with pixels near depth discontinuities zeroed (keypoints on silhouettes get wrong depth)."""
    if edge <= 0:
        return depth
    k = np.ones((5, 5), np.uint8)
    rng = cv2.dilate(depth, k) - cv2.erode(depth, k)
    return np.where(rng <= edge, depth, 0).astype(np.float32)


def _gray(color: U8) -> U8:
    return np.asarray(cv2.cvtColor(color, cv2.COLOR_RGB2GRAY), dtype=np.uint8)


class ORBTracker:
    """Frame-to-frame PnP with a keyframe fallback. ``track`` returns ``T_world_cam`` of the new frame."""

    def __init__(self, K: Intrinsics, config: TrackerConfig | None = None) -> None:
        self.K = K
        self.config = config or TrackerConfig()
        orb_create = cv2.ORB_create  # type: ignore[attr-defined]
        self._orb = orb_create(nfeatures=self.config.features, fastThreshold=10)
        self._bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=self.config.cross_check)
        self._s = _State()
        self._Km = K.matrix()
        self._pending: tuple[U8, F32, F64, int] | None = None

    def reset(self) -> None:
        self._s = _State()
        self._pending = None

    @property
    def keyframe_count(self) -> int:
        return len(self._s.keyframes)

    def _view(self, color: U8, depth: F32, T_world_cam: F64, index: int) -> _View:
        depth = _stable_depth(depth, self.config.depth_edge)
        g = _gray(color)
        sc = self.config.image_scale
        if sc != 1.0:
            size = (round(g.shape[1] * sc), round(g.shape[0] * sc))
            g = np.asarray(cv2.resize(g, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
        kps, desc = self._orb.detectAndCompute(g, None)
        if desc is None or not kps:
            return _View(T_world_cam, np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8),
                         np.zeros((0, 3), np.float32), index)  # fmt: skip
        uv = ((np.array([k.pt for k in kps], dtype=np.float32) + 0.5) / np.float32(sc) - 0.5).astype(
            np.float32
        )
        ui = np.clip(np.round(uv[:, 0]).astype(int), 0, self.K.width - 1)
        vi = np.clip(np.round(uv[:, 1]).astype(int), 0, self.K.height - 1)
        z = depth[vi, ui].astype(np.float64)
        ok = (z > self.config.depth_min) & (z < self.config.depth_max)
        x = (uv[:, 0] - self.K.cx) / self.K.fx * z
        y = (uv[:, 1] - self.K.cy) / self.K.fy * z
        pc = np.stack([x, y, z], 1)
        pw = pc @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
        pw[~ok] = np.nan
        return _View(T_world_cam, uv, np.asarray(desc, dtype=np.uint8), pw.astype(np.float32), index)

    def _pnp(self, ref: _View, kps: F32, desc: U8, T_guess: F64) -> TrackResult:
        if len(ref.desc) == 0 or len(desc) == 0:
            return TrackResult(None)
        matches = [m for m in self._bf.match(ref.desc, desc) if m.distance <= self.config.max_hamming]
        if not matches:
            return TrackResult(None)
        qi = np.array([m.queryIdx for m in matches])
        ti = np.array([m.trainIdx for m in matches])
        obj = ref.xyz_world[qi]
        good = np.all(np.isfinite(obj), axis=1)
        obj, img = obj[good], kps[ti[good]]
        if len(obj) < self.config.min_inliers:
            return TrackResult(None, matches=len(obj))
        T_cw = np.linalg.inv(T_guess)
        rvec0, _ = cv2.Rodrigues(T_cw[:3, :3])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj.astype(np.float64),
            img.astype(np.float64),
            self._Km,
            None,
            rvec=rvec0.copy(),
            tvec=T_cw[:3, 3].reshape(3, 1).copy(),
            useExtrinsicGuess=True,
            iterationsCount=self.config.ransac_iterations,
            reprojectionError=self.config.ransac_reproj_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        n_in = 0 if inl is None else len(inl)
        if not ok or n_in < self.config.min_inliers:
            return TrackResult(None, inliers=n_in, matches=len(obj))
        R, _ = cv2.Rodrigues(rvec)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, tvec.reshape(3)
        T_wc: F64 = np.linalg.inv(T).astype(np.float64)
        return TrackResult(T_wc, inliers=n_in, matches=len(obj), ok=True)

    def observe(self, color: U8, depth: F32, T_world_cam: F64, index: int = 0) -> None:
        """Register a frame whose pose is known (external source): the next ``track`` starts from it.
        Features are extracted lazily, only when a later ``track`` needs this frame."""
        self._pending = (color, depth, T_world_cam, index)
        s = self._s
        if not s.keyframes or s.since_keyframe + 1 >= self.config.keyframe_every:
            self._flush()
        else:
            s.since_keyframe += 1

    def _flush(self) -> None:
        if self._pending is not None:
            color, depth, T, index = self._pending
            self._pending = None
            self._update(self._view(color, depth, T, index), overlap=1.0)

    def add_keyframe(self, color: U8, depth: F32, T_world_cam: F64, index: int = 0) -> None:
        """Make this frame a keyframe (and the latest frame) now: for relocalising another tracker."""
        self._pending = None
        view = self._view(color, depth, T_world_cam, index)
        s = self._s
        s.last = view
        s.keyframes.append(view)
        s.since_keyframe = 0
        if len(s.keyframes) > self.config.keyframes_kept:
            s.keyframes.pop(0)

    def _update(self, view: _View, overlap: float) -> None:
        s = self._s
        s.last = view
        s.since_keyframe += 1
        c = self.config
        if not s.keyframes or s.since_keyframe >= c.keyframe_every or overlap < c.keyframe_min_overlap:
            s.keyframes.append(view)
            s.since_keyframe = 0
            if len(s.keyframes) > c.keyframes_kept:
                s.keyframes.pop(0)

    def track(self, color: U8, depth: F32, index: int = 0) -> TrackResult:
        """Pose of a new frame against the current keyframe (less drift than frame-to-frame), else the
        previous frame, else the nearest keyframes. Needs a prior frame (``observe`` or a tracked one)."""
        self._flush()
        s = self._s
        if s.last is None:
            return TrackResult(None, reference="none")
        cur = self._view(color, depth, s.last.T_world_cam, index)
        kf = s.keyframes[-1]
        res = self._pnp(kf, cur.kps, cur.desc, s.last.T_world_cam)
        res.reference = f"keyframe {kf.index}"
        kf_feats = max(1, int(np.isfinite(kf.xyz_world[:, 0]).sum()))
        overlap = res.inliers / kf_feats
        if not res.ok and s.last is not kf:
            res = self._pnp(s.last, cur.kps, cur.desc, s.last.T_world_cam)
            res.reference, overlap = "previous", 0.0
        if not res.ok:
            p = s.last.T_world_cam[:3, 3]
            near = sorted(s.keyframes[:-1], key=lambda k: float(np.linalg.norm(k.T_world_cam[:3, 3] - p)))
            for k in near[: self.config.fallback_keyframes]:
                r = self._pnp(k, cur.kps, cur.desc, s.last.T_world_cam)
                if r.ok:
                    res, overlap = (
                        TrackResult(r.T_world_cam, r.inliers, r.matches, f"keyframe {k.index}", True),
                        0.0,
                    )
                    break
        if res.ok and res.T_world_cam is not None:
            cur.T_world_cam = res.T_world_cam
            cur.xyz_world = self._view_points(cur, _stable_depth(depth, self.config.depth_edge))
            self._update(cur, overlap=overlap)
        return res

    def _view_points(self, v: _View, depth: F32) -> F32:
        ui = np.clip(np.round(v.kps[:, 0]).astype(int), 0, self.K.width - 1)
        vi = np.clip(np.round(v.kps[:, 1]).astype(int), 0, self.K.height - 1)
        z = depth[vi, ui].astype(np.float64)
        ok = (z > self.config.depth_min) & (z < self.config.depth_max)
        pc = np.stack(
            [(v.kps[:, 0] - self.K.cx) / self.K.fx * z, (v.kps[:, 1] - self.K.cy) / self.K.fy * z, z], 1
        )
        pw = pc @ v.T_world_cam[:3, :3].T + v.T_world_cam[:3, 3]
        pw[~ok] = np.nan
        out: F32 = pw.astype(np.float32)
        return out


class OdometryTracker:
    """Open3D ``t.pipelines.odometry.rgbd_odometry_multi_scale`` (point-to-plane) against the previous frame."""

    def __init__(self, K: Intrinsics, config: TrackerConfig | None = None) -> None:
        self.K = K
        self.config = config or TrackerConfig(method="odometry")
        self._Kt = o3c.Tensor.from_numpy(K.matrix())
        self._last: tuple[o3d.t.geometry.RGBDImage, F64] | None = None

    keyframe_count = 0

    def reset(self) -> None:
        self._last = None

    def _rgbd(self, color: U8, depth: F32) -> o3d.t.geometry.RGBDImage:
        c = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(color, dtype=np.float32) / 255))
        d = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth)))
        return o3d.t.geometry.RGBDImage(c, d)

    def observe(self, color: U8, depth: F32, T_world_cam: F64, index: int = 0) -> None:
        self._last = (self._rgbd(color, depth), T_world_cam)

    def track(self, color: U8, depth: F32, index: int = 0) -> TrackResult:
        if self._last is None:
            return TrackResult(None, reference="none")
        src = self._rgbd(color, depth)
        prev, T_prev = self._last
        try:
            res = o3d.t.pipelines.odometry.rgbd_odometry_multi_scale(
                src, prev, self._Kt, o3c.Tensor.from_numpy(np.eye(4)), 1.0, self.config.depth_max,
                [o3d.t.pipelines.odometry.OdometryConvergenceCriteria(n) for n in (10, 5, 3)],
                o3d.t.pipelines.odometry.Method.PointToPlane,
            )  # fmt: skip
        except RuntimeError:
            return TrackResult(None)
        if res.fitness < 0.1:
            return TrackResult(None)
        T_prev_cur = res.transformation.numpy()  # maps source (current) into target (previous) camera
        T = T_prev @ T_prev_cur
        self._last = (src, T)
        return TrackResult(T, inliers=int(res.fitness * 1000), ok=True)


@dataclass
class _Tracks:
    """The KLT state: the points followed into the latest frame and their world positions."""

    gray: U8  # the latest frame at the tracking scale (OpenCV's Python LK takes no prebuilt pyramid)
    uv: F32  # [N, 2] positions in the latest frame (tracking scale)
    xyz_world: F32  # [N, 3]
    T_world_cam: F64  # the latest frame's pose
    at_keyframe: int  # points kept at the last keyframe
    keyframe_index: int
    T_prev: F64 | None = None  # the pose before, for the constant-velocity prior


class KLTTracker:
    """Keyframe corners followed by pyramidal LK; PnP against their world points each frame.

    At a keyframe the surviving tracks keep their world points (measured at earlier keyframes: less drift)
    and new Shi-Tomasi corners, away from them, get theirs from this frame's depth and pose. Each frame: LK
    forward and backward (drop points whose round trip misses by more than ``klt_fb_px``), ``solvePnP``
    (Levenberg-Marquardt) from the constant-velocity prediction, drop points reprojecting further than
    ``klt_reproj_px``, refine again. Too few inliers: ORB relocalisation (``ORBTracker`` fed with the
    keyframes) against the latest and nearest keyframes, then new tracks from that frame."""

    def __init__(self, K: Intrinsics, config: TrackerConfig | None = None) -> None:
        self.K = K
        self.config = config or TrackerConfig()
        self._Km = K.matrix()
        self._orb = ORBTracker(K, self.config)
        self._t: _Tracks | None = None
        self._pending: tuple[U8, F32, F64, int] | None = None
        self.keyframes = 0
        self.relocalised = 0
        c = self.config
        self._win = (c.klt_window, c.klt_window)
        self._crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, c.klt_iterations, 0.03)

    def reset(self) -> None:
        self._t = None
        self._pending = None
        self._orb.reset()

    @property
    def keyframe_count(self) -> int:
        return self.keyframes

    def _small(self, color: U8) -> U8:
        g = _gray(color)
        sc = self.config.image_scale
        if sc != 1.0:
            size = (round(g.shape[1] * sc), round(g.shape[0] * sc))
            g = np.asarray(cv2.resize(g, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
        return g

    def _full(self, uv: F32) -> F32:
        sc = np.float32(self.config.image_scale)
        return np.asarray((uv + 0.5) / sc - 0.5, dtype=np.float32)

    def _keyframe(self, color: U8, depth: F32, T: F64, index: int, g: U8, keep: _Tracks | None) -> None:
        """New tracks at this frame: the kept ones plus new corners with world points from ``depth``."""
        c = self.config
        depth = _stable_depth(depth, c.depth_edge)
        uv_keep = keep.uv if keep is not None else np.zeros((0, 2), np.float32)
        xyz_keep = keep.xyz_world if keep is not None else np.zeros((0, 3), np.float32)
        want = c.klt_features - len(uv_keep)
        uv_new = np.zeros((0, 2), np.float32)
        if want > 0:
            mask = np.full(g.shape, 255, np.uint8)
            r = max(1, round(c.klt_min_distance))
            for x, y in np.round(uv_keep).astype(int):
                cv2.circle(mask, (int(x), int(y)), r, 0, -1)
            pts = cv2.goodFeaturesToTrack(
                g, maxCorners=want, qualityLevel=c.klt_quality, minDistance=c.klt_min_distance, mask=mask
            )
            if pts is not None:
                uv_new = pts.reshape(-1, 2).astype(np.float32)
        full = self._full(uv_new)
        ui = np.clip(np.round(full[:, 0]).astype(int), 0, self.K.width - 1)
        vi = np.clip(np.round(full[:, 1]).astype(int), 0, self.K.height - 1)
        z = depth[vi, ui].astype(np.float64)
        ok = (z > c.depth_min) & (z < c.depth_max)
        pc = np.stack(
            [(full[:, 0] - self.K.cx) / self.K.fx * z, (full[:, 1] - self.K.cy) / self.K.fy * z, z], 1
        )
        pw = (pc @ T[:3, :3].T + T[:3, 3])[ok].astype(np.float32)
        uv = np.concatenate([uv_keep, uv_new[ok]]).astype(np.float32)
        xyz = np.concatenate([xyz_keep, pw]).astype(np.float32)
        self._t = _Tracks(g, uv, xyz, T, len(uv), index, None if keep is None else keep.T_prev)
        self.keyframes += 1
        self._orb.add_keyframe(color, depth, T, index)

    def observe(self, color: U8, depth: F32, T_world_cam: F64, index: int = 0) -> None:
        """A frame whose pose is known (external source): the next ``track`` starts from it (tracks are
        made lazily, only when a ``track`` follows)."""
        self._pending = (color, depth, T_world_cam, index)

    def _flush(self) -> None:
        if self._pending is not None:
            color, depth, T, index = self._pending
            self._pending = None
            g = self._small(color)
            self._keyframe(color, depth, T, index, g, None)

    def _solve(self, obj: F32, img: F32, T_guess: F64) -> tuple[F64 | None, np.ndarray]:
        c = self.config
        T_cw = np.linalg.inv(T_guess)
        r0, _ = cv2.Rodrigues(T_cw[:3, :3])
        rvec: Any = r0
        tvec: Any = T_cw[:3, 3].reshape(3, 1).copy()
        obj64, img64 = obj.astype(np.float64), img.astype(np.float64)
        inl = np.ones(len(obj), bool)
        for thr in (4.0 * c.klt_reproj_px, c.klt_reproj_px):
            if inl.sum() < c.min_inliers:
                return None, inl
            ok, rvec, tvec = cv2.solvePnP(
                obj64[inl], img64[inl], self._Km, None, rvec=rvec, tvec=tvec, useExtrinsicGuess=True,
                flags=cv2.SOLVEPNP_ITERATIVE,
            )  # fmt: skip
            if not ok:
                return None, inl
            proj, _ = cv2.projectPoints(obj64, rvec, tvec, self._Km, None)
            err = np.linalg.norm(proj.reshape(-1, 2) - img64, axis=1)
            inl = err < thr
        if inl.sum() < c.min_inliers:
            return None, inl
        ok, rvec, tvec = cv2.solvePnP(
            obj64[inl], img64[inl], self._Km, None, rvec=rvec, tvec=tvec, useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
        R, _ = cv2.Rodrigues(rvec)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, tvec.reshape(3)
        return np.linalg.inv(T).astype(np.float64), inl

    def track(self, color: U8, depth: F32, index: int = 0) -> TrackResult:
        """Pose of a new frame from the tracks of the previous one. Needs a prior frame (``observe`` or a
        tracked one)."""
        self._flush()
        t = self._t
        if t is None:
            return TrackResult(None, reference="none")
        c = self.config
        g = self._small(color)
        res = TrackResult(None, reference=f"keyframe {t.keyframe_index}")
        if len(t.uv) >= c.min_inliers:
            p0 = t.uv.reshape(-1, 1, 2)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(t.gray, g, p0, None, winSize=self._win,
                                                  maxLevel=c.klt_levels, criteria=self._crit)  # fmt: skip
            good = st1.reshape(-1) == 1
            if c.klt_fb_px > 0:
                p0b, st2, _ = cv2.calcOpticalFlowPyrLK(g, t.gray, p1, None, winSize=self._win,
                                                       maxLevel=c.klt_levels, criteria=self._crit)  # fmt: skip
                fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
                good &= (st2.reshape(-1) == 1) & (fb < c.klt_fb_px)
            uv1 = p1.reshape(-1, 2)[good]
            xyz = t.xyz_world[good]
            res.matches = int(good.sum())
            if res.matches >= c.min_inliers:
                T_prior = t.T_world_cam
                if t.T_prev is not None:  # constant velocity
                    T_prior = t.T_world_cam @ (np.linalg.inv(t.T_prev) @ t.T_world_cam)
                T, inl = self._solve(xyz, self._full(uv1), T_prior)
                if T is not None:
                    res = TrackResult(T, int(inl.sum()), res.matches, res.reference, True)
                    keep = _Tracks(g, uv1[inl], xyz[inl], T, t.at_keyframe, t.keyframe_index, t.T_world_cam)
                    n = len(keep.uv)
                    if n < c.klt_min_tracked or n < c.klt_keyframe_ratio * t.at_keyframe:
                        self._keyframe(color, depth, T, index, g, keep)
                    else:
                        self._t = keep
                    return res
        # lost: ORB relocalisation against the keyframes, then fresh tracks from this frame
        r = self._orb.track(color, depth, index)
        if r.ok and r.T_world_cam is not None:
            self.relocalised += 1
            self._keyframe(color, depth, r.T_world_cam, index, g, None)
            return TrackResult(r.T_world_cam, r.inliers, r.matches, f"relocalised ({r.reference})", True)
        return res


Tracker = KLTTracker | ORBTracker | OdometryTracker


def make_tracker(K: Intrinsics, config: TrackerConfig) -> Tracker:
    if config.method == "klt":
        return KLTTracker(K, config)
    return ORBTracker(K, config) if config.method == "orb" else OdometryTracker(K, config)
