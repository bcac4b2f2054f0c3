"""The online mapper: pose source -> TSDF fusion -> (background) Gaussians, plus held-out evaluation
and the publishing hook that turns the current state into a :class:`scene_model.SceneModel`."""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from scene_model import AABB, MapperStats, RobotPose, SceneBounds, SceneModel

from ._config import MapperConfig
from ._fusion import TSDFFusion
from ._geometry import ate_rmse
from ._metrics import psnr, ssim
from ._poses import ExternalPoses, PoseEstimate, PoseManager, PoseSourceKind, SupervisionGate
from .datasets._frame import F64, Dataset, Frame, Intrinsics, PoseSample
from .gaussians._optimizer import GaussianMapper, downsample
from .localization._localizer import Localizer


@dataclass
class HeldOut:
    index: int
    T_world_cam: F64
    color: torch.Tensor  # [h, w, 3] observed at the render resolution
    valid: torch.Tensor  # [h, w]
    T_reference: F64 | None = None


@dataclass
class Timings:
    frames: int = 0
    skipped: int = 0
    tracking_s: float = 0.0
    fusion_s: float = 0.0
    ingest_s: float = 0.0
    submit_s: float = 0.0
    gaussians_s: float = 0.0  # a recording: the optimiser's take-in after each frame (not in ingest_s)
    before_fuse_s: float = 0.0  # the before_fuse hook (e.g. the semantic layer's prediction; not in fusion_s)
    not_localized: int = 0  # frames neither fused nor supervised: no trusted pose


@dataclass
class FrameResult:
    index: int
    pose: PoseEstimate | None
    held_out: bool
    supervised: bool


@dataclass
class EvalResult:
    psnr: float
    ssim: float
    psnr_tsdf_baseline: float
    ssim_tsdf_baseline: float
    views: int
    images: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    # the same PSNRs over the pixels where the TSDF raycast has a surface (holes, e.g. no depth return, excluded)
    psnr_surface: float = float("nan")
    psnr_tsdf_surface: float = float("nan")
    # per held-out view: PSNR(Gaussians over TSDF) - PSNR(TSDF colour), all pixels and surface pixels
    gains: list[float] = field(default_factory=list)
    gains_surface: list[float] = field(default_factory=list)
    view_indices: list[int] = field(default_factory=list)

    def gain_summary(self) -> dict[str, float]:
        """min / median / max of the per-view gains (dB), all pixels and surface pixels."""
        out: dict[str, float] = {}
        for tag, g in (("", self.gains), ("_surface", self.gains_surface)):
            a = np.asarray([x for x in g if math.isfinite(x)], np.float64)
            for name, f in (("min", np.min), ("median", np.median), ("max", np.max)):
                out[f"psnr_gain{tag}_{name}"] = round(float(f(a)), 3) if a.size else float("nan")
        return out


class Mapper:
    """Feed frames with :meth:`ingest`; Gaussians optimise in a background thread after :meth:`start`."""

    def __init__(
        self,
        config: MapperConfig,
        K: Intrinsics,
        external: ExternalPoses | None = None,
        rasterizer_device: str = "cpu",
        shadow_blank: Callable[[float], bool] | None = None,
    ) -> None:
        self.config = config
        self.K = K
        self.fusion = TSDFFusion(config.fusion)
        shadow = config.pose.source is PoseSourceKind.SHADOW
        self.poses = PoseManager(
            K, PoseSourceKind.AUTO if shadow else config.pose.source, external, config.pose.tracker
        )
        # source="shadow": the primary (external) backed by the shadow tracker and relocalisation
        self.localizer = (
            Localizer(K, config.pose.localization, external, shadow_blank, config.pose.tracker)
            if shadow
            else None
        )
        self.map_resets = 0  # times the fused map lost frames or was replaced (must stay 0)
        self._map_state = (id(self.fusion), 0)
        self.pose_log: list[tuple[int, str, float]] = []  # (frame index, source, confidence) of fused frames
        self.gate = SupervisionGate(config.gate)
        self.gaussians = (
            GaussianMapper(self.fusion, K, config.gaussians, device=rasterizer_device)
            if config.gaussians.enabled
            else None
        )
        self.timings = Timings()
        self.trajectory: list[tuple[int, float, F64]] = []
        self.reference: dict[int, F64] = {}
        self.held_out: list[HeldOut] = []
        self.last_timestamp = 0.0
        self._t_start: float | None = None
        # called with (frame, T_world_cam, K [3, 3]) after the frame's pose is known, before it is fused:
        # the map still holds only the earlier frames (the semantic layer's novel-view prediction,
        # ``SemanticMapper.predict_frame``)
        self.before_fuse: Callable[[Frame, F64, F64], object] | None = None
        self._K_matrix: F64 = np.asarray(K.matrix(), np.float64)

    def start(self) -> None:
        if self.gaussians is not None:
            self.gaussians.start()

    def stop(self) -> None:
        if self.gaussians is not None:
            self.gaussians.stop()

    def is_held_out(self, index: int) -> bool:
        n = self.config.eval.holdout_every
        return index % n == n - 1

    def ingest(self, frame: Frame) -> FrameResult:
        if self._t_start is None:
            self._t_start = time.perf_counter()
        t0 = time.perf_counter()
        pose = self.localizer.estimate(frame) if self.localizer is not None else self.poses.estimate(frame)
        t1 = time.perf_counter()
        self.timings.tracking_s += t1 - t0
        if frame.T_world_cam is not None:
            self.reference[frame.index] = frame.T_world_cam
        if pose is None:  # not localized: neither fused nor handed to the Gaussians
            self.timings.skipped += 1
            if self.localizer is not None:
                self.timings.not_localized += 1
            return FrameResult(frame.index, None, False, False)
        self.pose_log.append((frame.index, pose.source, pose.confidence))
        T = pose.T_world_cam
        hook = 0.0
        if self.before_fuse is not None:
            self.before_fuse(frame, T, self._K_matrix)
            hook = time.perf_counter() - t1
            self.timings.before_fuse_s += hook
        self.fusion.integrate(frame.depth, frame.color, self.K, T)
        state = (id(self.fusion), self.fusion.frames)
        if state[0] != self._map_state[0] or state[1] < self._map_state[1]:
            self.map_resets += 1
        self._map_state = state
        t2 = time.perf_counter()
        self.timings.fusion_s += t2 - t1 - hook
        self.timings.frames += 1
        self.trajectory.append((frame.index, frame.timestamp, T))
        self.last_timestamp = frame.timestamp
        held = self.is_held_out(frame.index)
        supervised = False
        if self.gaussians is not None:
            g = self.gaussians.config
            if held:
                col, valid = downsample(frame.color, frame.depth, g.render_width, g.render_height)
                self.held_out.append(HeldOut(frame.index, T.copy(), col, valid, frame.T_world_cam))
            elif self.gate.accept(frame):
                self.gaussians.submit(frame.index, frame.timestamp, frame.color, frame.depth, T)
                supervised = True
        self.timings.submit_s += time.perf_counter() - t2
        return FrameResult(frame.index, pose, held, supervised)

    def ingest_recorded(self, frame: Frame) -> FrameResult:
        """A recording's frame (``eval.schedule='recording'``, no thread): ingest, then the Gaussian
        optimiser takes the view in with its ``steps_per_view`` steps before the next frame, so what it
        learns does not depend on the machine's load. That time is ``timings.gaussians_s``; the caller keeps
        it out of ``timings.ingest_s``."""
        res = self.ingest(frame)
        if self.gaussians is not None:
            t0 = time.perf_counter()
            self.gaussians.take_in()
            self.timings.gaussians_s += time.perf_counter() - t0
        return res

    def run(self, dataset: Dataset, frames: list[int] | None = None) -> None:
        idx = frames if frames is not None else list(range(len(dataset)))
        t0 = time.perf_counter()
        for i in idx:
            self.ingest(dataset[i])
        self.timings.ingest_s += time.perf_counter() - t0

    # ---- metrics ------------------------------------------------------------------------------------
    def ate_cm(self) -> float | None:
        pairs = [(T, self.reference[i]) for i, _, T in self.trajectory if i in self.reference]
        if len(pairs) < 3:
            return None
        est = np.stack([p[0] for p in pairs])
        ref = np.stack([p[1] for p in pairs])
        return 100.0 * ate_rmse(est, ref)

    def evaluate(self, images: int = 0) -> EvalResult | None:
        """PSNR/SSIM on the held-out views: TSDF colour alone vs Gaussians composited over it."""
        if self.gaussians is None or not self.held_out:
            return None
        gm = self.gaussians
        ps, ss, pb, sb, pss, pbs = [], [], [], [], [], []
        idx: list[int] = []
        shots = []
        pick = (
            set(np.linspace(0, len(self.held_out) - 1, images).round().astype(int).tolist())
            if images
            else set()
        )
        for k, h in enumerate(self.held_out):
            r = self.fusion.raycast(gm.K, h.T_world_cam)
            base = torch.from_numpy(r.color)
            out = gm.render(h.T_world_cam, base).color.clamp(0, 1).cpu().numpy()
            obs = h.color.numpy()
            b = r.color
            ps.append(psnr(out, obs))
            pb.append(psnr(b, obs))
            surf = r.depth > 0
            pss.append(psnr(out, obs, surf))
            pbs.append(psnr(b, obs, surf))
            ss.append(ssim(out, obs))
            sb.append(ssim(b, obs))
            idx.append(h.index)
            if k in pick:
                shots.append((h.index, obs, b, out))
        return EvalResult(
            psnr=float(np.mean(ps)),
            ssim=float(np.mean(ss)),
            psnr_tsdf_baseline=float(np.mean(pb)),
            ssim_tsdf_baseline=float(np.mean(sb)),
            views=len(ps),
            images=shots,
            psnr_surface=float(np.mean(pss)),
            psnr_tsdf_surface=float(np.mean(pbs)),
            gains=[a - b for a, b in zip(ps, pb, strict=True)],
            gains_surface=[a - b for a, b in zip(pss, pbs, strict=True)],
            view_indices=idx,
        )

    def fps(self) -> dict[str, float]:
        t = self.timings
        tf = t.tracking_s + t.fusion_s
        return {
            "ingest": t.frames / t.ingest_s if t.ingest_s > 0 else 0.0,
            "tracking_fusion": t.frames / tf if tf > 0 else 0.0,
            "tracking_ms": 1000 * t.tracking_s / max(1, t.frames),
            "fusion_ms": 1000 * t.fusion_s / max(1, t.frames),
        }

    @staticmethod
    def peak_memory_mb() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    # ---- outputs ------------------------------------------------------------------------------------
    def save_mesh(self, path: str | Path) -> int:
        import open3d as o3d

        mesh = self.fusion.extract_mesh()
        o3d.io.write_triangle_mesh(str(path), mesh)  # type: ignore[arg-type]
        return len(mesh.triangles)

    def save_gaussians(self, path: str | Path) -> int:
        if self.gaussians is None:
            return 0
        with self.gaussians.lock:
            self.gaussians.model.save_ply(path)
            return len(self.gaussians.model)

    def trajectory_samples(self) -> list[PoseSample]:
        return [PoseSample(timestamp=t, T=T) for _, t, T in self.trajectory]

    # ---- publishing hook ----------------------------------------------------------------------------
    def scene_model(
        self, version: int, timestamp: float | None = None, scene_id: str = "default"
    ) -> SceneModel:
        """The mapper's current state as a Scene Model version (no objects yet: the semantic layer adds
        them). Bounds: the fused surface's box (0.5 / 99.5th percentiles of its points, the compiled
        ``surface_positions``), widened in x/y to the camera's path; floor: its 2nd-percentile z; robot:
        the newest camera pose."""
        pts = self.fusion.surface_positions()
        if len(pts):
            lo = np.percentile(pts, 0.5, axis=0)
            hi = np.percentile(pts, 99.5, axis=0)
            floor_z = float(np.percentile(pts[:, 2], 2.0))
        else:
            lo = hi = np.zeros(3)
            floor_z = 0.0
        if self.trajectory:  # the camera's path is free space the robot has been in: inside the map
            cams = np.array([T[:2, 3] for _, _, T in self.trajectory])
            lo, hi = lo.copy(), hi.copy()
            lo[:2] = np.minimum(lo[:2], cams.min(axis=0)) if len(pts) else cams.min(axis=0)
            hi[:2] = np.maximum(hi[:2], cams.max(axis=0)) if len(pts) else cams.max(axis=0)
        robot = None
        if self.trajectory:
            _, t, T = self.trajectory[-1]
            fwd = T[:3, 2]
            robot = RobotPose(
                position=(float(T[0, 3]), float(T[1, 3]), float(T[2, 3])),
                yaw=float(math.atan2(fwd[1], fwd[0])),
                timestamp=max(0.0, float(t)),
            )
        src = "tracker" if self.poses.counts["tracker"] > self.poses.counts["external"] else "external"
        loc = self.localizer
        stats = MapperStats(
            frames=self.timings.frames,
            fps=round(self.fps()["tracking_fusion"], 3),
            pose_source=src if loc is None else loc.source,
            localized=loc is None or loc.state.value != "not_localized",
            localization_state="nominal" if loc is None else loc.state.value,
            pose_confidence=1.0 if loc is None else round(float(loc.confidence), 4),
            frames_not_localized=self.timings.not_localized,
        )
        return SceneModel(
            scene_id=scene_id,
            version=version,
            timestamp=max(0.0, float(self.last_timestamp if timestamp is None else timestamp)),
            bounds=SceneBounds(
                aabb=AABB(min=tuple(map(float, lo)), max=tuple(map(float, hi))),  # type: ignore[arg-type]
                floor_z=floor_z,
            ),
            gaussian_count=0 if self.gaussians is None else len(self.gaussians.model),
            mapper=stats,
            robot=robot,
        )
