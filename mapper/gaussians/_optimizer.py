"""Online Gaussian mapping over the TSDF (GPS-SLAM style).

Frames are handed over with :meth:`GaussianMapper.submit` (a non-blocking append; ingest never waits).
Live, a background thread takes them in (dropping the oldest when it falls behind); a recording calls
:meth:`GaussianMapper.take_in` after each frame instead (no thread, no drops, a fixed number of steps
per view). The thread raycasts the TSDF at each new view (base colour, depth, confidence), seeds Gaussians
on the surface where the current render's photometric error is high and the TSDF is confident, and runs
optimisation steps over the recent frames and the keyframes. Rendering composites the Gaussians over the
TSDF base colour. Pruning removes transparent, oversized and geometrically inconsistent Gaussians
(far from the fused surface: in observed free space or deep behind it).
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from .._fusion import TSDFFusion
from .._threads import background_priority
from ..datasets._frame import F32, F64, U8, Intrinsics
from ._adam import RowAdam
from ._model import GaussianModel
from ._rasterize import Camera, Rasterizer, RenderOutput, default_rasterizer, quat_to_rotmat, removal_delta
from ._stream import SplatPublisher


class GaussianConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    rasterizer: Literal["auto", "tiled", "sorted", "gsplat"] = Field(
        default="auto", description="auto: gsplat on CUDA when installed, else the numba tile rasterizer"
    )
    render_width: int = Field(default=160, gt=0)
    render_height: int = Field(default=120, gt=0)
    sh_degree: int = Field(default=0, ge=0, le=3)
    seed_error: float = Field(default=0.15, gt=0, description="mean |RGB| error (0..1) that seeds")
    seed_min_weight: float = Field(default=2.0, ge=0, description="TSDF weight a seed pixel needs")
    seed_stride: int = Field(default=1, ge=1)
    seed_holes: bool = Field(
        default=True, description="also seed where the TSDF render has no surface, at the observed depth"
    )
    seed_far: bool = Field(
        default=True,
        description="also seed where neither the TSDF nor the observed depth has a surface (no depth return: "
        "sky through a window, out of range), at far_depth",
    )
    far_depth: float = Field(default=6.0, gt=0, description="metres, depth of the far seeds")
    loss_pixels: Literal["all", "depth"] = Field(
        default="all",
        description="photometric loss over all pixels, or only where the observed depth is valid",
    )
    max_new_per_view: int = Field(default=600, gt=0)
    max_gaussians: int = Field(default=30000, gt=0)
    init_opacity: float = Field(default=0.7, gt=0, lt=1)
    init_scale_px: float = Field(default=0.6, gt=0, description="seed sigma in render pixels")
    lr_means: float = 5e-4
    lr_log_scales: float = 1e-2
    lr_quats: float = 1e-3
    lr_opacity: float = 5e-2
    lr_sh_dc: float = 2e-2
    lr_sh_rest: float = 2.5e-4
    lr_means_final: float = Field(
        default=0.1, gt=0, le=1, description="means lr decays exponentially to this fraction at lr_steps"
    )
    lr_steps: int = Field(default=3000, gt=0)
    densify_every: int = Field(default=100, gt=0, description="optimisation steps between densifications")
    densify_grad: float = Field(
        default=2e-4,
        gt=0,
        description="mean view-space position gradient (|dL/dxy| in pixels x max(W, H)/2, 3DGS's units) that "
        "clones (small) or splits (large) a Gaussian",
    )
    densify_min_views: int = Field(default=3, ge=1, description="renders a Gaussian needs before densifying")
    split_scale: float = Field(
        default=0.01, gt=0, description="metres: larger Gaussians split, smaller clone"
    )
    max_densify_per_pass: int = Field(default=2000, ge=0)
    recent_window: int = Field(default=4, gt=0)
    keyframe_every: int = Field(default=2, gt=0, description="every n-th processed view is kept")
    max_keyframes: int = Field(default=100, gt=0)
    steps_per_view: int = Field(
        default=2, ge=0, description="online: optimisation steps between two new views taken from the queue"
    )
    reseed_every: int = Field(default=40, gt=0, description="optimisation steps between seeding passes")
    prune_every: int = Field(default=50, gt=0)
    min_opacity: float = Field(default=0.02, ge=0)
    max_scale: float = Field(default=0.15, gt=0, description="metres")
    prune_min_tsdf_weight: float = Field(default=3.0, ge=0)
    prune_harmful: bool = Field(
        default=True,
        description="drop Gaussians whose removal lowers the squared error of the training views they touch "
        "(exact one-at-a-time removal effect, summed over the views): online over the recent window at "
        "every prune, after the final optimisation over every keyframe",
    )
    harmful_rounds: int = Field(default=3, ge=1, description="final passes (removing some changes the rest)")
    harmful_min_updates: int = Field(
        default=3,
        ge=0,
        description="online, only Gaussians the optimiser has updated this often are judged (a fresh seed "
        "gets its chance first); the final pass judges all",
    )
    threads: int = Field(default=1, gt=0, description="torch threads of the optimisation thread")
    raster_threads: int = Field(
        default=0, ge=0, description="threads of the CPU tile rasterizer's kernels (0: one per core)"
    )
    max_pending: int = Field(default=8, gt=0, description="frames waiting for the thread; oldest dropped")


@dataclass
class TrainView:
    index: int
    timestamp: float
    T_world_cam: F64
    color: torch.Tensor  # [h, w, 3] float32 observed, 0..1
    valid: torch.Tensor  # [h, w] bool observed depth valid
    obs_depth: torch.Tensor | None = None  # [h, w] observed depth (nearest), metres
    base: torch.Tensor | None = None  # [h, w, 3] TSDF raycast colour
    depth: torch.Tensor | None = None  # [h, w] TSDF raycast depth
    weight: torch.Tensor | None = None  # [h, w] TSDF weight
    steps: int = 0


@dataclass
class GaussianStats:
    steps: int = 0
    seeded: int = 0
    pruned: int = 0
    pruned_harmful: int = 0
    densified: int = 0
    dropped_frames: int = 0
    views: int = 0
    optimise_seconds: float = 0.0
    last_loss: float = float("nan")
    losses: list[float] = field(default_factory=list)


def downsample(color: U8, depth: F32, w: int, h: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Area-average colour (0..1) and a validity mask at ``w x h``."""
    c, valid, _ = downsample_with_depth(color, depth, w, h)
    return c, valid


def downsample_with_depth(
    color: U8, depth: F32, w: int, h: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Area-average colour (0..1), a validity mask and nearest-sampled depth at ``w x h``."""
    import cv2

    c = cv2.resize(color, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    d = np.asarray(cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST), dtype=np.float32)
    return torch.from_numpy(c), torch.from_numpy(d > 0), torch.from_numpy(d)


def camera(K: Intrinsics, T_world_cam: F64) -> Camera:
    return Camera(K=K, T_cam_world=torch.from_numpy(np.linalg.inv(T_world_cam).astype(np.float32)))


class GaussianMapper:
    def __init__(
        self,
        fusion: TSDFFusion,
        K_full: Intrinsics,
        config: GaussianConfig | None = None,
        rasterizer: Rasterizer | None = None,
        device: str = "cpu",
        seed: int = 0,
    ) -> None:
        self.config = c = config or GaussianConfig()
        self.fusion = fusion
        self.K = K_full.scaled(c.render_width, c.render_height)
        self.device = torch.device(device)
        self.model = GaussianModel(c.sh_degree, device)
        self.rasterizer = rasterizer or default_rasterizer(device, c.rasterizer, c.raster_threads)
        self.stats = GaussianStats()
        self.stream = SplatPublisher()  # the scene stream's snapshot + delta per published version
        self.lock = threading.RLock()
        self._pending: deque[TrainView] = deque()
        self._pending_lock = threading.Lock()
        self.recent: deque[TrainView] = deque(maxlen=c.recent_window)
        self.keyframes: list[TrainView] = []
        self._adam = RowAdam(device=self.device)
        self._grad_acc = torch.zeros(0, device=self.device)
        self._grad_cnt = torch.zeros(0, device=self.device)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._rng = random.Random(seed)
        self._gen = torch.Generator().manual_seed(seed)
        self._since_kf = 0
        self._refreshed_at = -1
        self._uniform = False

    # ---- ingest side (non-blocking) ---------------------------------------------------------------
    def submit(self, index: int, timestamp: float, color: U8, depth: F32, T_world_cam: F64) -> None:
        c = self.config
        col, valid, dep = downsample_with_depth(color, depth, c.render_width, c.render_height)
        dev = self.device
        view = TrainView(index, timestamp, T_world_cam.copy(), col.to(dev), valid.to(dev), dep.to(dev))
        with self._pending_lock:
            self._pending.append(view)
            while len(self._pending) > c.max_pending:
                self._pending.popleft()
                self.stats.dropped_frames += 1
        self._wake.set()

    # ---- thread -------------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gaussian-optimiser", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and take in the views still queued (at most ``max_pending``: nothing is lost)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            self.process_pending()

    def _run(self) -> None:
        # background work (mapper._threads): the ingest thread gets the cores first, and the raster pool's
        # threads this thread starts inherit the lower priority
        background_priority()
        torch.set_num_threads(self.config.threads)
        while not self._stop.is_set():
            did = self.process_pending(max_views=1)
            if self.keyframes or self.recent:
                for _ in range(self.config.steps_per_view if did else 1):
                    self.step()
            elif not did:
                self._wake.wait(0.05)
                self._wake.clear()

    def take_in(self) -> int:
        """The thread's loop without its clock, for a recording: every queued view is taken in, each
        followed by ``steps_per_view`` steps, before the caller's next frame. Nothing is dropped and the
        steps do not depend on the machine's load (the thread, live, steps as long as it has time and
        drops views it cannot take in); returns the views taken in."""
        torch.set_num_threads(self.config.threads)
        n = 0
        while self.process_pending(max_views=1):
            n += 1
            for _ in range(self.config.steps_per_view):
                self.step()
        return n

    def optimise_for(self, seconds: float, max_steps: int | None = None) -> int:
        """Synchronous optimisation (after ingest, or in tests); returns the steps taken. Views are then drawn
        uniformly from all keyframes and recent views (online, half the steps go to the recent window)."""
        torch.set_num_threads(self.config.threads)
        self.process_pending()
        self._uniform = True
        if self._refreshed_at != self.fusion.frames:
            self.refresh_all()
        t_end = time.perf_counter() + seconds
        n = 0
        while time.perf_counter() < t_end and (max_steps is None or n < max_steps):
            if not self.step():
                break
            n += 1
        if self.config.prune_harmful:
            for _ in range(self.config.harmful_rounds):
                if self.prune_harmful(self.training_views(), min_updates=0) == 0:
                    break
        return n

    def training_views(self) -> list[TrainView]:
        """Every view kept for optimisation: the keyframes and the recent window."""
        return self.keyframes + [v for v in self.recent if v not in self.keyframes]

    def removal_effect(self, views: list[TrainView]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per Gaussian, summed over ``views``: the change of the views' squared error (composite over each
        view's TSDF base, against the observed colour) if that Gaussian alone were removed (negative: the
        views get better without it), and the pixels it touches."""
        with self.lock, torch.no_grad():
            n = len(self.model)
            delta = torch.zeros(n, dtype=torch.float64)
            pixels = torch.zeros(n, dtype=torch.float64)
            if n == 0:
                return delta, pixels
            g = self.model.activated()
            for v in views:
                if v.base is None:
                    continue
                d, p = removal_delta(
                    g, camera(self.K, v.T_world_cam), v.base, v.color, self.config.raster_threads
                )
                delta += d
                pixels += p
            return delta, pixels

    def prune_harmful(self, views: list[TrainView], min_updates: int | None = None) -> int:
        """Drop the Gaussians whose removal improves the ``views`` they touch (``removal_effect`` < 0),
        among those the optimiser updated at least ``min_updates`` times (default: the config's); returns
        how many."""
        k = self.config.harmful_min_updates if min_updates is None else min_updates
        with self.lock:
            delta, pixels = self.removal_effect(views)
            bad = (delta < 0) & (pixels > 0)
            if k > 0:
                bad &= self._adam.t.cpu() >= k
            n = int(bad.sum())
            if n:
                self._keep(~bad.to(self.model.means.device))
                self.stats.pruned_harmful += n
                self.stats.pruned += n
            return n

    def process_pending(self, max_views: int | None = None) -> bool:
        did = False
        n = 0
        while max_views is None or n < max_views:
            n += 1
            with self._pending_lock:
                if not self._pending:
                    return did
                view = self._pending.popleft()
            self._prepare(view)
            with self.lock:
                self._seed(view)
                self.recent.append(view)
                self._since_kf += 1
                if not self.keyframes or self._since_kf >= self.config.keyframe_every:
                    self.keyframes.append(view)
                    self._since_kf = 0
                    if len(self.keyframes) > self.config.max_keyframes:
                        # keep the first, thin the rest evenly
                        self.keyframes.pop(1 + self._rng.randrange(len(self.keyframes) - 1))
                self.stats.views += 1
            did = True
        return did

    def _prepare(self, view: TrainView) -> None:
        r = self.fusion.raycast(self.K, view.T_world_cam)
        view.base = torch.from_numpy(r.color).to(self.device)
        view.depth = torch.from_numpy(r.depth).to(self.device)
        view.weight = torch.from_numpy(r.weight).to(self.device)

    # ---- rendering ----------------------------------------------------------------------------------
    def render(self, view_T_world_cam: F64, base: torch.Tensor, K: Intrinsics | None = None) -> RenderOutput:
        K = K or self.K
        with self.lock:
            if len(self.model) == 0:
                z = torch.zeros(K.height, K.width, device=base.device)
                return RenderOutput(
                    color=base, alpha=z, depth=z, visible=torch.zeros(0, dtype=torch.bool),
                    radii=torch.zeros(0, dtype=torch.long),
                )  # fmt: skip
            with torch.no_grad():
                return self.rasterizer.render(self.model.activated(), camera(K, view_T_world_cam), base)

    # ---- seeding ------------------------------------------------------------------------------------
    def _seed(self, view: TrainView) -> int:
        c = self.config
        if view.base is None or view.depth is None or view.weight is None:
            return 0
        room = c.max_gaussians - len(self.model)
        if room <= 0:
            return 0
        with torch.no_grad():
            render = self.render(view.T_world_cam, view.base).color
            err = (render - view.color).abs().mean(-1)
            surf = (view.depth > 0) & (view.weight >= c.seed_min_weight)
            where = surf & view.valid
            if c.seed_holes and view.obs_depth is not None:
                where |= (view.depth <= 0) & view.valid
            if c.seed_far:
                where |= (view.depth <= 0) & ~view.valid
            cand = (err > c.seed_error) & where
            if c.seed_stride > 1:
                grid = torch.zeros_like(cand)
                grid[:: c.seed_stride, :: c.seed_stride] = True
                cand &= grid
            idx = torch.nonzero(cand.reshape(-1)).squeeze(1)
            n = min(len(idx), c.max_new_per_view, room)
            if n == 0:
                return 0
            # the highest-error pixels first, then a random subset of ties
            e = err.reshape(-1)[idx]
            idx = idx[torch.argsort(e, descending=True)[:n]]
            v = torch.div(idx, self.K.width, rounding_mode="floor").float()
            u = (idx % self.K.width).float()
            z = view.depth.reshape(-1)[idx]
            if view.obs_depth is not None:
                z = torch.where(z > 0, z, view.obs_depth.reshape(-1)[idx])
            z = torch.where(z > 0, z, torch.full_like(z, c.far_depth))
            xc = (u - self.K.cx) / self.K.fx * z
            yc = (v - self.K.cy) / self.K.fy * z
            pc = torch.stack([xc, yc, z], 1)
            T = torch.from_numpy(view.T_world_cam.astype(np.float32)).to(pc.device)
            pw = pc @ T[:3, :3].T + T[:3, 3]
            scale = z / self.K.fx * c.init_scale_px * c.seed_stride
            rgb = view.color.reshape(-1, 3)[idx]
        self._append(pw, scale, rgb)
        self.stats.seeded += n
        return n

    # ---- optimisation -------------------------------------------------------------------------------
    def _append(self, means: torch.Tensor, scale: torch.Tensor, rgb: torch.Tensor) -> None:
        n = means.shape[0]
        self.model.append(means, scale, rgb, self.config.init_opacity)
        self._adam.extend(n)
        self._grad_acc = torch.cat([self._grad_acc, torch.zeros(n, device=self.device)])
        self._grad_cnt = torch.cat([self._grad_cnt, torch.zeros(n, device=self.device)])

    def _keep(self, keep: torch.Tensor) -> None:
        """Drop rows (model, Adam moments, densification statistics stay aligned)."""
        self.model.keep(keep)
        self._adam.keep(keep)
        self._grad_acc = self._grad_acc[keep]
        self._grad_cnt = self._grad_cnt[keep]

    def _lrs(self) -> dict[str, float]:
        c = self.config
        f = c.lr_means_final ** min(1.0, self.stats.steps / c.lr_steps)
        return {
            "means": c.lr_means * f,
            "log_scales": c.lr_log_scales,
            "quats": c.lr_quats,
            "opacity_logits": c.lr_opacity,
            "sh_dc": c.lr_sh_dc,
            "sh_rest": c.lr_sh_rest,
        }

    def _pick(self) -> TrainView | None:
        pool = list(self.recent) + self.keyframes
        if not pool:
            return None
        if self._uniform:
            return self._rng.choice(self.keyframes + [v for v in self.recent if v not in self.keyframes])
        # half the steps on the recent window, half on keyframes (spread over the whole history)
        if self.recent and (not self.keyframes or self._rng.random() < 0.5):
            return self._rng.choice(list(self.recent))
        return self._rng.choice(self.keyframes)

    def step(self) -> bool:
        with self.lock:
            view = self._pick()
            if view is None or len(self.model) == 0 or view.base is None:
                return False
            t0 = time.perf_counter()
            params = self.model.tensors()
            for t in params.values():
                t.requires_grad_(True)
                t.grad = None
            out = self.rasterizer.render(self.model.activated(), camera(self.K, view.T_world_cam), view.base)
            if self.config.loss_pixels == "depth":
                mask = view.valid[..., None].to(out.color.dtype)
                loss = ((out.color - view.color).abs() * mask).sum() / (mask.sum() * 3).clamp(min=1)
            else:
                loss = (out.color - view.color).abs().mean()
            loss.backward()  # type: ignore[no-untyped-call]
            vis = out.visible
            self._adam.step(params, vis, self._lrs())
            if out.means2d is not None and out.means2d.grad is not None:
                # [N, 2] here, [1, N, 2] from gsplat (the tensor whose gradient it retains)
                g2 = out.means2d.grad.detach().reshape(-1, 2).norm(dim=1) * (
                    0.5 * max(self.K.width, self.K.height)
                )
                self._grad_acc[vis] += g2[vis]
                self._grad_cnt[vis] += 1
            view.steps += 1
            self.stats.steps += 1
            self.stats.last_loss = float(loss.detach())
            self.stats.losses.append(self.stats.last_loss)
            if len(self.stats.losses) > 2000:
                del self.stats.losses[:1000]
            if self.stats.steps % self.config.densify_every == 0:
                self.densify()
            if self.stats.steps % self.config.prune_every == 0:
                self.prune()
            if self.stats.steps % self.config.reseed_every == 0:
                self._refresh_and_reseed()
            self.stats.optimise_seconds += time.perf_counter() - t0
            return True

    def _refresh_and_reseed(self) -> None:
        """Refresh one keyframe's TSDF base (the volume keeps growing) and seed where it is still wrong."""
        if not self.keyframes:
            return
        kf = self._rng.choice(self.keyframes)
        self._prepare(kf)
        self._seed(kf)

    def prune(self) -> int:
        """Drop transparent, oversized and geometrically inconsistent Gaussians; returns how many."""
        c = self.config
        with self.lock, torch.no_grad():
            m = self.model
            if len(m) == 0:
                return 0
            opa = torch.sigmoid(m.opacity_logits)
            big = torch.exp(m.log_scales).max(dim=1).values
            tsdf, w = self.fusion.sdf_at(m.means.detach().cpu().numpy())
            far = torch.from_numpy((np.abs(tsdf) >= 0.999) & (w >= c.prune_min_tsdf_weight))
            keep = (opa >= c.min_opacity) & (big <= c.max_scale) & ~far.to(m.means.device)
            n = int((~keep).sum())
            if n:
                self._keep(keep)
                self.stats.pruned += n
        if c.prune_harmful and self.recent:
            n += self.prune_harmful([v for v in self.recent if v.base is not None])
        return n

    def densify(self) -> int:
        """3DGS-style: Gaussians whose mean view-space gradient is high are cloned (small) or split in two
        (large, children sampled from the parent with scales / 1.6); returns how many were added."""
        c = self.config
        with self.lock, torch.no_grad():
            m = self.model
            if len(m) == 0:
                return 0
            avg = self._grad_acc / self._grad_cnt.clamp(min=1)
            cand = (self._grad_cnt >= c.densify_min_views) & (avg >= c.densify_grad)
            self._grad_acc.zero_()
            self._grad_cnt.zero_()
            idx = torch.nonzero(cand).squeeze(1)
            room = min(c.max_densify_per_pass, c.max_gaussians - len(m))
            if room <= 0 or len(idx) == 0:
                return 0
            idx = idx[torch.argsort(avg[idx], descending=True)][:room]
            scales = torch.exp(m.log_scales[idx])
            big = scales.max(dim=1).values > c.split_scale
            clone, split = idx[~big], idx[big]
            added = 0
            rows: dict[str, list[torch.Tensor]] = {f: [] for f in m.FIELDS}
            if len(clone):
                for f in m.FIELDS:
                    rows[f].append(getattr(m, f)[clone].detach().clone())
            if len(split):
                R = quat_to_rotmat(torch.nn.functional.normalize(m.quats[split], dim=1))
                s_ = torch.exp(m.log_scales[split])
                parent = m.means[split].detach().clone()
                for k in range(2):
                    z = torch.randn(len(split), 3, generator=self._gen).to(s_.device) * s_
                    pos = parent + (R @ z[:, :, None])[:, :, 0]
                    if k == 0:  # the parent becomes the first child
                        m.means[split] = pos
                        m.log_scales[split] = m.log_scales[split] - math.log(1.6)
                        self._adam.reset_rows(split)
                    else:
                        rows["means"].append(pos)
                        rows["log_scales"].append(m.log_scales[split].clone())
                        for f in ("quats", "opacity_logits", "sh_dc", "sh_rest"):
                            rows[f].append(getattr(m, f)[split].detach().clone())
            new = {f: torch.cat(v, 0) for f, v in rows.items() if v}
            if new:
                added = new["means"].shape[0]
                m.append_raw(new, m.instance[torch.cat([clone, split])])
                self._adam.extend(added)
                self._grad_acc = torch.cat([self._grad_acc, torch.zeros(added, device=self.device)])
                self._grad_cnt = torch.cat([self._grad_cnt, torch.zeros(added, device=self.device)])
            self.stats.densified += added
            return added

    def refresh_all(self) -> None:
        """Raycast every keyframe's TSDF base again (after ingest the volume is final: the Gaussians are
        composited over this base at evaluation, so train on the same)."""
        for v in self.keyframes + [v for v in self.recent if v not in self.keyframes]:
            self._prepare(v)
        self._refreshed_at = self.fusion.frames
