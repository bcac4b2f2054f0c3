"""Pose sources: external poses (robot SLAM, kinematics, motion capture) from a file or a stream,
interpolated to frame time with a time offset; the inline tracker; and the switch between them that keeps
the map continuous. Plus supervision-frame gating (gyro rate, else image sharpness)."""

from __future__ import annotations

import bisect
import threading
from collections import deque
from enum import StrEnum
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ._errors import ConfigError, DatasetError, PoseError
from ._geometry import interpolate_poses, pose_from_tq
from ._tracking import TrackerConfig, TrackResult, make_tracker
from .datasets._frame import F64, Frame, Intrinsics, PoseSample
from .datasets._io import read_log
from .datasets._tum import read_stamped_list


class PoseSourceKind(StrEnum):
    EXTERNAL = "external"
    TRACKER = "tracker"
    AUTO = "auto"  # external when it has a pose for the frame, tracker otherwise
    SHADOW = "shadow"  # external primary backed by a shadow tracker and keyframe relocalisation


class ExternalPoses:
    """A time-ordered stream of ``T_world_X`` samples. ``pose_at(t)`` interpolates (SLERP + linear) at
    ``t + time_offset``; returns ``None`` outside the covered time or across a gap longer than ``max_gap``.
    ``T_x_cam`` is the camera's pose in the tracked body frame (identity when the source tracks the camera)."""

    def __init__(
        self,
        samples: list[PoseSample] | None = None,
        time_offset: float = 0.0,
        max_gap: float = 0.5,
        T_x_cam: F64 | None = None,
    ) -> None:
        self.time_offset = time_offset
        self.max_gap = max_gap
        self.T_x_cam = np.eye(4) if T_x_cam is None else np.asarray(T_x_cam, dtype=np.float64)
        self._t: list[float] = []
        self._T: list[F64] = []
        self._sigma: list[float | None] = []
        self._lock = threading.Lock()
        for s in samples or []:
            self.push(s)

    def __len__(self) -> int:
        return len(self._t)

    def push(self, sample: PoseSample) -> None:
        """Append one sample (a live stream); timestamps must increase."""
        with self._lock:
            if self._t and sample.timestamp <= self._t[-1]:
                raise PoseError(f"external pose timestamp {sample.timestamp} is not after {self._t[-1]}")
            self._t.append(float(sample.timestamp))
            self._T.append(sample.T)
            self._sigma.append(sample.sigma)

    def latest(self) -> float | None:
        """The newest sample's timestamp (None: no sample yet)."""
        with self._lock:
            return self._t[-1] if self._t else None

    def pose_at(self, t: float) -> F64 | None:
        q = t + self.time_offset
        with self._lock:
            if not self._t or q < self._t[0] - 1e-9 or q > self._t[-1] + 1e-9:
                return None
            j = bisect.bisect_left(self._t, q)
            lo, hi = max(0, j - 1), min(len(self._t) - 1, j)
            if j < len(self._t) and abs(self._t[j] - q) < 1e-9:
                lo = hi = j
            if self._t[hi] - self._t[lo] > self.max_gap:
                return None
            if lo == hi:
                T = self._T[lo]
            else:
                T = interpolate_poses(
                    np.array([self._t[lo], self._t[hi]]), np.stack([self._T[lo], self._T[hi]]), np.array([q])
                )[0]
        out: F64 = T @ self.T_x_cam
        return out

    def sigma_at(self, t: float) -> float | None:
        """The larger reported position sigma of the samples around ``t`` (None: the source reports none)."""
        q = t + self.time_offset
        with self._lock:
            if not self._t:
                return None
            j = bisect.bisect_left(self._t, q)
            near = [s for s in self._sigma[max(0, j - 1) : j + 1] if s is not None]
        return max(near) if near else None

    @classmethod
    def from_file(cls, path: str | Path, fps: float = 30.0, **kw: object) -> ExternalPoses:
        """A TUM-format file (``t tx ty tz qx qy qz qw``) or a Redwood ``.log`` (timestamps ``i / fps``)."""
        p = Path(path)
        if p.suffix == ".log":
            samples = [PoseSample(timestamp=i / fps, T=T) for i, T in enumerate(read_log(p))]
        else:
            rows = read_stamped_list(p)
            if any(len(v) != 7 for _, v in rows):
                raise DatasetError(str(p), "rows must be 'timestamp tx ty tz qx qy qz qw'")
            samples = [
                PoseSample(
                    timestamp=t,
                    T=pose_from_tq(np.array([float(x) for x in v[:3]]), np.array([float(x) for x in v[3:]])),
                )
                for t, v in rows
            ]
        return cls(samples, **kw)  # type: ignore[arg-type]


class PoseEstimate(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    T_world_cam: F64
    source: Literal["external", "tracker", "shadow", "reloc"]
    inliers: int = 0
    confidence: float = Field(default=1.0, ge=0, le=1)
    state: str = Field(default="nominal", description="localization state (see mapper.localization)")


class PoseManager:
    """Chooses the pose for each frame and keeps the map frame continuous across source switches.

    The tracker always starts from the last pose used (external or tracked). When the external source comes
    back after a tracker segment, a correction ``C`` is fixed so that ``C @ T_external`` equals the tracked
    pose at the hand-over frame; the map is never reset or shifted."""

    def __init__(
        self,
        K: Intrinsics,
        mode: PoseSourceKind = PoseSourceKind.AUTO,
        external: ExternalPoses | None = None,
        tracker: TrackerConfig | None = None,
    ) -> None:
        self.mode = mode
        self.external = external
        self.tracker = make_tracker(K, tracker or TrackerConfig())
        self.correction = np.eye(4)
        self._last_source: str | None = None
        self._initialised = False
        self.counts = {"external": 0, "tracker": 0, "lost": 0}
        if mode is PoseSourceKind.EXTERNAL and external is None:
            raise ConfigError("pose_source", "external mode needs external poses")

    def set_mode(self, mode: PoseSourceKind) -> None:
        """Switch at run time; the next frame continues from the last pose."""
        if mode is PoseSourceKind.EXTERNAL and self.external is None:
            raise ConfigError("pose_source", "external mode needs external poses")
        self.mode = mode

    def estimate(self, frame: Frame) -> PoseEstimate | None:
        """The frame's ``T_world_cam``, or ``None`` when no source can give one (frame should be skipped)."""
        ext = self.external.pose_at(frame.timestamp) if self.external is not None else None
        if not self._initialised:
            # anchor: the external pose, else the dataset's own first pose, else the identity
            if ext is not None and self.mode is not PoseSourceKind.TRACKER:
                T0, src = ext, "external"
            else:
                T0, src = (frame.T_world_cam if frame.T_world_cam is not None else np.eye(4)), "tracker"
            self.tracker.observe(frame.color, frame.depth, T0, frame.index)
            self._initialised = True
            self._last_source = src
            self.counts[src] += 1
            return PoseEstimate(T_world_cam=T0, source=src)  # type: ignore[arg-type]
        use_ext = ext is not None and self.mode is not PoseSourceKind.TRACKER
        if self.mode is PoseSourceKind.EXTERNAL and ext is None:
            self.counts["lost"] += 1
            return None
        if use_ext:
            assert ext is not None
            if self._last_source == "tracker":
                r = self.tracker.track(frame.color, frame.depth, frame.index)
                if r.ok and r.T_world_cam is not None:
                    self.correction = r.T_world_cam @ np.linalg.inv(ext)
            T = self.correction @ ext
            self.tracker.observe(frame.color, frame.depth, T, frame.index)
            self._last_source = "external"
            self.counts["external"] += 1
            return PoseEstimate(T_world_cam=T, source="external")
        res: TrackResult = self.tracker.track(frame.color, frame.depth, frame.index)
        if not res.ok or res.T_world_cam is None:
            self.counts["lost"] += 1
            return None
        self._last_source = "tracker"
        self.counts["tracker"] += 1
        return PoseEstimate(T_world_cam=res.T_world_cam, source="tracker", inliers=res.inliers)


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian (higher = sharper)."""
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


class GateConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    method: Literal["auto", "gyro", "sharpness", "off"] = "auto"
    max_gyro_rad_s: float = Field(default=1.0, gt=0)
    sharpness_ratio: float = Field(default=0.6, gt=0, description="keep frames >= ratio x recent median")
    window: int = Field(default=30, gt=1)


class SupervisionGate:
    """Decides whether a frame may supervise the Gaussians (motion blur gating). Fusion uses every frame."""

    def __init__(self, config: GateConfig | None = None) -> None:
        self.config = config or GateConfig()
        self._recent: deque[float] = deque(maxlen=self.config.window)
        self.rejected = 0

    def accept(self, frame: Frame) -> bool:
        c = self.config
        if c.method == "off":
            return True
        if c.method == "gyro" or (c.method == "auto" and frame.gyro is not None):
            if frame.gyro is None:
                raise ConfigError("gate.method", "gyro gating needs frames with gyro data")
            ok = float(np.linalg.norm(frame.gyro)) <= c.max_gyro_rad_s
        else:
            g = cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY)
            g = cv2.resize(g, (g.shape[1] // 2, g.shape[0] // 2), interpolation=cv2.INTER_AREA)
            s = sharpness(g)
            ok = not self._recent or s >= c.sharpness_ratio * float(np.median(self._recent))
            self._recent.append(s)
        if not ok:
            self.rejected += 1
        return ok
