"""TSDF fusion on Open3D's ``t.geometry.VoxelBlockGrid`` with depth weighted by a sensor noise model.

Two integration paths share one grid layout (``tsdf`` [-1, 1], ``weight``, ``color`` RGB 0..255 as Open3D stores it):

- ``weighting="noise"`` (default): our integration written on the grid's own buffers, weighting each
  observation by ``w(z) = (sigma(z_ref) / sigma(z))^2`` with the D455-like ``sigma(z) = sigma0 + k2 z^2``.
  ``kernel="compiled"`` (default on CPU): a numba kernel on numpy views of the buffers (``_kernels.py``);
  ``kernel="torch"``: the same update in torch through DLPack, the slow reference (and the CUDA path);
- ``weighting="uniform"``: Open3D's native ``integrate`` (weight 1 per observation).

With the noise weight forced to 1 the torch path reproduces Open3D's native update (tested), and the compiled
kernel reproduces the torch path, with and without the noise weights (tested). Raycasting returns depth,
colour and the trilinearly interpolated TSDF weight (confidence).
"""

from __future__ import annotations

import threading
import time
from typing import Literal, Protocol

import numpy as np
import open3d as o3d
import open3d.core as o3c
import torch
import torch.utils.dlpack
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ._errors import ConfigError, FusionError
from ._kernels import integrate_blocks, surface_crossings, touch_blocks
from ._raycast import block_lut, march_args, march_rows, raycast_grid, warm_up
from .datasets._frame import F32, F64, I32, U8, Intrinsics


class NoiseModel(BaseModel):
    """Depth noise ``sigma(z) = sigma0 + k2 * z^2`` metres (defaults: D455-like, ~2% at 4 m)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sigma0: float = Field(default=0.001, gt=0)
    k2: float = Field(default=0.0025, ge=0)
    z_ref: float = Field(
        default=4.0,
        gt=0,
        description="depth at which the weight is 1 (one far observation; nearer ones count more)",
    )

    def sigma(self, z: F64 | F32 | float) -> F64:
        return np.asarray(self.sigma0 + self.k2 * np.asarray(z, dtype=np.float64) ** 2)

    def weight(self, z: F64 | F32 | float) -> F64:
        return np.asarray((self.sigma(self.z_ref) / self.sigma(z)) ** 2)


class FusionConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    voxel_size: float = Field(default=0.02, gt=0, description="metres")
    block_resolution: int = Field(default=8, ge=4, description="voxels a block side: a power of two")
    block_count: int = Field(default=40000, gt=0, description="initial hash-map capacity (grows)")
    trunc_voxels: float = Field(default=4.0, gt=0, description="truncation distance in voxels")
    pixel_rule: Literal["nearest", "floor"] | None = Field(
        default=None,
        description="which depth / colour pixel a voxel takes: 'nearest', the pixel whose centre is nearest "
        "the voxel's projection (pixel centres at integer coordinates, as the raycasters, the renderers and "
        "the camera intrinsics put them), or 'floor', Open3D's integrate rule (the pixel whose corner is below "
        "it: half a pixel off in u and v, which shifts every fused silhouette); None: nearest, and floor with "
        "uniform weighting (Open3D's native integrate, which has only its own rule)",
    )
    depth_min: float = Field(default=0.1, ge=0)
    depth_max: float = Field(default=5.0, gt=0)
    weighting: Literal["noise", "uniform"] = "noise"
    noise: NoiseModel = NoiseModel()
    kernel: Literal["compiled", "torch"] = Field(
        default="compiled",
        description="noise-weighted update: numba kernel on the grid's buffers (CPU), or the torch reference "
        "(always used on CUDA)",
    )
    device: str = Field(default="auto", description="'auto' (CUDA:0 when present), 'CPU:0' or 'CUDA:0'")
    raycast_weight_threshold: float = Field(default=1.0, ge=0, description="min TSDF weight for a surface")
    max_weight: float | None = Field(
        default=None,
        ge=1.0,
        le=1e9,
        allow_inf_nan=False,
        description="cap on a voxel's accumulated weight (KinectFusion's W_max), in the noise model's units (1 = "
        "one observation at z_ref; one at 1 m weighs ~137): a capped map keeps following new views (a moved "
        "object, a closer look) instead of averaging them into everything seen before; None: no cap",
    )

    @field_validator("block_resolution")
    @classmethod
    def _power_of_two(cls, v: int) -> int:
        if v & (v - 1):
            raise ValueError(f"must be a power of two (voxel lookups shift and mask), got {v}")
        return v

    raycaster: Literal["auto", "compiled", "open3d"] = Field(
        default="auto",
        description="auto: our compiled raycaster on the CPU (Open3D 0.20's CPU ray_cast can overflow its range "
        "buffer and crash), Open3D's ray_cast on CUDA",
    )
    torch_threads: int = Field(
        default=1,
        gt=0,
        description="torch intra-op threads for the weighted update (Open3D's OpenMP pool runs beside it; "
        "oversubscribing 2 cores made the update ~10x slower under load)",
    )


def resolve_device(name: str) -> o3c.Device:
    if name == "auto":
        return o3c.Device("CUDA:0") if o3d.core.cuda.is_available() else o3c.Device("CPU:0")
    try:
        dev = o3c.Device(name)
    except RuntimeError as exc:
        raise ConfigError("fusion.device", f"Open3D does not know device {name!r}") from exc
    if dev.get_type() == o3c.Device.DeviceType.CUDA and not o3d.core.cuda.is_available():
        raise ConfigError("fusion.device", f"{name} requested but this Open3D build has no CUDA device")
    return dev


def _torch(t: o3c.Tensor) -> torch.Tensor:
    return torch.utils.dlpack.from_dlpack(t.to_dlpack())  # type: ignore[no-untyped-call]


def o3d_tensor(a: np.ndarray) -> o3c.Tensor:
    """A float64/float32 numpy array as an Open3D CPU tensor (copied, contiguous)."""
    return o3c.Tensor.from_numpy(np.ascontiguousarray(a))


class RaycastResult(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    depth: F32  # [H, W] float32 metres, 0 = no surface
    color: F32  # [H, W, 3] float32 RGB in [0, 1]
    weight: F32  # [H, W] float32 interpolated TSDF weight (confidence), 0 = no surface


class IdleGate(Protocol):
    """When a background reader may run: ``busy()`` while the mapper works on a frame; ``wait_idle`` blocks
    until it is done (or ``timeout_s``)."""

    def busy(self) -> bool: ...

    def wait_idle(self, timeout_s: float) -> None: ...


class TSDFFusion:
    """A thread-safe TSDF volume. All poses are ``T_world_cam`` (OpenCV camera)."""

    def __init__(self, config: FusionConfig | None = None) -> None:
        self.config = config or FusionConfig()
        self.device = resolve_device(self.config.device)
        c = self.config
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
            attr_channels=((1), (1), (3)),  # type: ignore[arg-type]
            voxel_size=c.voxel_size,
            block_resolution=c.block_resolution,
            block_count=c.block_count,
            device=self.device,
        )
        self.lock = threading.RLock()
        # writer priority for yielding readers (``raycast(..., yield_to_writer=True)``): ``integrate`` raises
        # the flag before it takes the lock; such a reader checks it between row bands, lets the lock go
        # and parks until the frame is fused (the ingest never waits for a background raycast)
        self._writer_pending = False
        self._reader_parked = False
        self._park_cv = threading.Condition(threading.Lock())
        self.reader_yields = 0  # times a yielding raycast let a writer go first
        self.frames = 0
        self._lut: tuple[tuple[int, int], np.ndarray, np.ndarray] | None = None
        self._tdev = "cuda" if self.device.get_type() == o3c.Device.DeviceType.CUDA else "cpu"
        if c.weighting == "uniform" and c.max_weight is not None:
            raise ConfigError(
                "fusion.max_weight", "Open3D's native (uniform) integrate has no weight cap: use noise"
            )
        if c.weighting == "uniform" and c.pixel_rule == "nearest":
            raise ConfigError(
                "fusion.pixel_rule", "Open3D's native (uniform) integrate takes the floor pixel: use noise"
            )
        if self._tdev == "cuda" and not torch.cuda.is_available() and c.weighting == "noise":
            raise ConfigError("fusion.weighting", "noise weighting on CUDA needs a CUDA build of torch")
        if self._tdev == "cpu" and c.raycaster in ("auto", "compiled"):
            warm_up()  # not in the first background raycast: loading the kernel holds the GIL

    @property
    def trunc(self) -> float:
        return self.config.trunc_voxels * self.config.voxel_size

    @property
    def pixel_rule(self) -> Literal["nearest", "floor"]:
        """``FusionConfig.pixel_rule`` resolved: nearest, or floor with uniform weighting."""
        c = self.config
        if c.pixel_rule is not None:
            return c.pixel_rule
        return "floor" if c.weighting == "uniform" else "nearest"

    def _K(self, K: Intrinsics) -> o3c.Tensor:
        return o3d_tensor(K.matrix())

    @staticmethod
    def _extrinsic(T_world_cam: F64) -> o3c.Tensor:
        return o3d_tensor(np.linalg.inv(T_world_cam).astype(np.float64))

    def integrate(self, depth: F32, color: U8, K: Intrinsics, T_world_cam: F64) -> None:
        """Fuse one frame: ``depth`` [H, W] float32 metres, ``color`` [H, W, 3] uint8."""
        if depth.dtype != np.float32 or depth.shape != (K.height, K.width):
            raise FusionError(
                f"depth must be [{K.height}, {K.width}] float32, got {depth.shape} {depth.dtype}"
            )
        if color.dtype != np.uint8 or color.shape != (K.height, K.width, 3):
            raise FusionError(
                f"color must be [{K.height}, {K.width}, 3] uint8, got {color.shape} {color.dtype}"
            )
        c = self.config
        self._writer_pending = True
        try:
            with self.lock:
                if c.weighting == "noise" and c.kernel == "compiled" and self._tdev == "cpu":
                    self._integrate_compiled(depth, color, K, T_world_cam, None)
                    self.frames += 1
                    return
                d_img = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth))).to(
                    self.device
                )
                Kt, ext = self._K(K), self._extrinsic(T_world_cam)
                blocks = self.vbg.compute_unique_block_coordinates(
                    d_img, Kt, ext, 1.0, c.depth_max, c.trunc_voxels
                )
                if c.weighting == "uniform":
                    c01 = np.ascontiguousarray(color, dtype=np.float32) / np.float32(255.0)
                    c_img = o3d.t.geometry.Image(o3c.Tensor.from_numpy(c01)).to(self.device)
                    self.vbg.integrate(blocks, d_img, c_img, Kt, Kt, ext, 1.0, c.depth_max, c.trunc_voxels)
                else:
                    prev = torch.get_num_threads()
                    torch.set_num_threads(c.torch_threads)
                    try:
                        self._integrate_weighted(blocks, depth, color, K, T_world_cam, None)
                    finally:
                        torch.set_num_threads(prev)
                self.frames += 1
        except RuntimeError as exc:
            raise FusionError(f"Open3D integration failed: {exc}") from exc
        finally:
            self._writer_pending = False
            if self._reader_parked:
                with self._park_cv:
                    self._park_cv.notify_all()

    def touched_blocks(self, depth: F32, K: Intrinsics, T_world_cam: F64) -> I32:
        """``[B, 3] int32`` block coordinates a frame touches: Open3D's ``compute_unique_block_coordinates``
        selection (same blocks, tested), computed by our kernel."""
        c = self.config
        return touch_blocks(
            depth, K.fx, K.fy, K.cx, K.cy, np.asarray(T_world_cam, np.float64),
            c.voxel_size * c.block_resolution, self.trunc, c.depth_max,
        )  # fmt: skip

    def _integrate_weighted(
        self,
        blocks: o3c.Tensor,
        depth: F32,
        color: U8,
        K: Intrinsics,
        T_world_cam: F64,
        fixed_weight: float | None,
    ) -> None:
        c = self.config
        hm = self.vbg.hashmap()
        hm.activate(blocks)
        buf, _ = hm.find(blocks)
        vox_xyz, vox_idx = self.vbg.voxel_coordinates_and_flattened_indices(buf)
        tsdf = _torch(self.vbg.attribute("tsdf")).view(-1)
        wgt = _torch(self.vbg.attribute("weight")).view(-1)
        col = _torch(self.vbg.attribute("color")).view(-1, 3)
        with torch.no_grad():
            x = _torch(vox_xyz)  # [M, 3] float32 world
            idx = _torch(vox_idx)  # [M] int64 flattened voxel index
            T_cam_world = np.linalg.inv(T_world_cam)
            R = T_cam_world[:3, :3].astype(np.float32)
            t = T_cam_world[:3, 3].astype(np.float32)
            x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
            xc = x0 * float(R[0, 0]) + x1 * float(R[0, 1]) + x2 * float(R[0, 2]) + float(t[0])
            yc = x0 * float(R[1, 0]) + x1 * float(R[1, 1]) + x2 * float(R[1, 2]) + float(t[1])
            z = x0 * float(R[2, 0]) + x1 * float(R[2, 1]) + x2 * float(R[2, 2]) + float(t[2])
            u = xc.div_(z).mul_(K.fx).add_(K.cx)
            v = yc.div_(z).mul_(K.fy).add_(K.cy)
            inside = (z > 0) & (u >= 0) & (v >= 0) & (u <= K.width - 1) & (v <= K.height - 1)
            if self.pixel_rule == "nearest":  # u, v >= 0 here: long() is the floor
                u, v = u.add_(0.5), v.add_(0.5)
            pix = torch.where(inside, v.long() * K.width + u.long(), 0)
            dt = torch.from_numpy(np.ascontiguousarray(depth)).view(-1).to(x.device)
            D = dt.take(pix)
            sdf = D - z
            ok = inside & (D > 0) & (D <= c.depth_max) & (sdf >= -self.trunc)
            sel = ok.nonzero().squeeze(1)
            vi = idx.index_select(0, sel)
            Dm = D.index_select(0, sel)
            s = sdf.index_select(0, sel).clamp_(max=self.trunc).div_(self.trunc)
            pm = pix.index_select(0, sel)
            if fixed_weight is not None:
                w = torch.full_like(Dm, fixed_weight)
            else:
                n = c.noise
                sref = n.sigma0 + n.k2 * n.z_ref**2
                w = (sref / (n.sigma0 + n.k2 * Dm * Dm)) ** 2
            ct = torch.from_numpy(np.ascontiguousarray(color)).view(-1, 3).to(x.device)
            C = ct.index_select(0, pm).float()  # Open3D stores colour as 0..255
            W = wgt.index_select(0, vi)
            Wn = W + w
            tsdf.index_copy_(0, vi, (tsdf.index_select(0, vi) * W + s * w) / Wn)
            a = (W / Wn).unsqueeze(1)
            col.index_copy_(0, vi, col.index_select(0, vi) * a + C * (1 - a))
            wgt.index_copy_(0, vi, Wn if c.max_weight is None else Wn.clamp(max=c.max_weight))

    def _integrate_compiled(
        self, depth: F32, color: U8, K: Intrinsics, T_world_cam: F64, fixed_weight: float | None
    ) -> None:
        """Block selection and update, both compiled (CPU). The caller holds the lock."""
        c = self.config
        keys = self.touched_blocks(depth, K, T_world_cam)
        if len(keys) == 0:
            return
        blocks = o3c.Tensor.from_numpy(keys)
        hm = self.vbg.hashmap()
        hm.activate(blocks)  # may grow (reallocate) the buffers: take the views after it
        buf, _ = hm.find(blocks)
        T_cw = np.linalg.inv(T_world_cam)
        n = c.noise
        fixed = -1.0 if fixed_weight is None else fixed_weight
        sref = n.sigma0 + n.k2 * n.z_ref**2
        cap = -1.0 if c.max_weight is None else c.max_weight
        half = 0.5 if self.pixel_rule == "nearest" else 0.0
        params = [c.voxel_size, self.trunc, c.depth_max, n.sigma0, n.k2, sref, fixed, cap, half]
        integrate_blocks(
            keys,
            buf.cpu().numpy().astype(np.int64),
            *self._buffers(),
            np.ascontiguousarray(depth, dtype=np.float32),
            np.ascontiguousarray(color, dtype=np.uint8),
            np.concatenate([T_cw[:3, :3].reshape(-1), T_cw[:3, 3]]).astype(np.float32),
            np.array([K.fx, K.fy, K.cx, K.cy], np.float32),
            np.array(params, np.float32),
            c.block_resolution,
        )

    def integrate_compiled_uniform(self, depth: F32, color: U8, K: Intrinsics, T_world_cam: F64) -> None:
        """The compiled kernel with weight 1 (compared with Open3D's native ``integrate`` in a test)."""
        with self.lock:
            self._integrate_compiled(depth, color, K, T_world_cam, 1.0)
            self.frames += 1

    def integrate_reference_uniform(self, depth: F32, color: U8, K: Intrinsics, T_world_cam: F64) -> None:
        """The torch path with weight 1: must equal Open3D's native ``integrate`` (test oracle)."""
        c = self.config
        with self.lock:
            d_img = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth))).to(self.device)
            blocks = self.vbg.compute_unique_block_coordinates(
                d_img, self._K(K), self._extrinsic(T_world_cam), 1.0, c.depth_max, c.trunc_voxels
            )
            self._integrate_weighted(blocks, depth, color, K, T_world_cam, 1.0)
            self.frames += 1

    def raycast(
        self,
        K: Intrinsics,
        T_world_cam: F64,
        *,
        yield_to_writer: bool = False,
        idle: IdleGate | None = None,
        prior: tuple[F32, float] | None = None,
    ) -> RaycastResult:
        """Depth, colour and TSDF weight of the fused surface seen from ``T_world_cam`` at ``K``'s size.

        ``yield_to_writer`` (a background reader; the compiled CPU raycaster): march on the calling thread
        alone in bands of rows and, whenever ``integrate`` is waiting, let it fuse its frame first, then go
        on over the newer map (rows marched before the pause show the map one frame older). ``idle`` (implies
        it): also pause while ``idle.busy()`` (the mapper is working on a frame) until ``idle.wait_idle``.
        ``prior`` = (expected depth [H, W], window m), e.g. the view's sensor depth: each pixel with one
        marches only ``[d - window, d + window]`` (``_raycast.march_args``; the CUDA path ignores it)."""
        use = self.config.raycaster
        if use == "auto":
            use = "open3d" if self._tdev == "cuda" else "compiled"
        if use == "compiled" and self._tdev == "cpu":
            if yield_to_writer or idle is not None:
                return self._raycast_yielding(K, T_world_cam, idle, prior)
            return self._raycast_compiled(K, T_world_cam, prior)
        return self._raycast_open3d(K, T_world_cam)

    def _raycast_params(self) -> tuple[float, float, float, float, float, int]:
        c = self.config
        return (
            c.voxel_size,
            self.trunc,
            c.depth_min,
            c.depth_max,
            c.raycast_weight_threshold,
            c.block_resolution,
        )

    def _raycast_yielding(
        self,
        K: Intrinsics,
        T_world_cam: F64,
        idle: IdleGate | None,
        prior: tuple[F32, float] | None,
        band_pixels: int = 512,
    ) -> RaycastResult:
        H, W = K.height, K.width
        out = (
            np.zeros((H, W), np.float32),
            np.zeros((H, W, 3), np.float32),
            np.zeros((H, W), np.float32),
        )
        band = max(1, band_pixels // max(1, W))
        r = 0
        while r < H:
            with self.lock:  # the buffers may have been reallocated while we were parked: fresh views
                lut, lo = self._block_table()
                args = march_args(
                    lut,
                    lo,
                    *self._buffers(),
                    T_world_cam,
                    (K.fx, K.fy, K.cx, K.cy),
                    self._raycast_params(),
                    out,
                    prior,
                )
                while r < H and not self._writer_pending and not (idle is not None and idle.busy()):
                    march_rows(r, min(H, r + band), args)
                    r += band
            if r < H:  # a frame is being ingested or waits to be fused: it goes first
                self.reader_yields += 1
                if self._writer_pending:
                    with self._park_cv:
                        self._reader_parked = True
                        self._park_cv.wait_for(lambda: not self._writer_pending, timeout=1.0)
                        self._reader_parked = False
                if idle is not None:
                    idle.wait_idle(1.0)
        return RaycastResult(depth=out[0], color=out[1], weight=out[2])

    def _buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The grid's TSDF [N], weight [N] and colour [N, 3] buffers as NumPy views (CPU; take them again
        after anything that may grow the hash map: it reallocates them). The caller holds the lock."""
        return (
            self.vbg.attribute("tsdf").numpy().reshape(-1),
            self.vbg.attribute("weight").numpy().reshape(-1),
            self.vbg.attribute("color").numpy().reshape(-1, 3),
        )

    def _block_table(self) -> tuple[np.ndarray, np.ndarray]:
        hm = self.vbg.hashmap()
        stamp = (self.frames, int(hm.size()))
        if self._lut is None or self._lut[0] != stamp:
            bufs = hm.active_buf_indices().cpu().numpy().astype(np.int64)
            keys = hm.key_tensor().cpu().numpy()[bufs]
            self._lut = (stamp, *block_lut(keys, bufs))
        return self._lut[1], self._lut[2]

    def _raycast_compiled(
        self, K: Intrinsics, T_world_cam: F64, prior: tuple[F32, float] | None = None
    ) -> RaycastResult:
        """Our numba raycaster on the grid's buffers (``_raycast.py``): no range map to overflow."""
        with self.lock:
            lut, lo = self._block_table()
            depth, color, weight = raycast_grid(
                lut,
                lo,
                *self._buffers(),
                np.asarray(T_world_cam, np.float64),
                (K.fx, K.fy, K.cx, K.cy),
                (K.width, K.height),
                self._raycast_params(),
                prior=prior,
            )
        return RaycastResult(depth=depth, color=color, weight=weight)

    def snapshot(self) -> TSDFSnapshot:
        """A frozen copy of the map as it is now (``TSDFSnapshot``): the active blocks' TSDF, weight and
        colour, their block table, the raycast parameters and the generation (``frames``). It renders
        what ``raycast`` renders now (the compiled raycaster over the same voxels, tested equal on the
        CPU) and keeps doing so while this map fuses more frames. Copies only the active blocks
        (``block_resolution**3 * 5 * 4`` bytes each), under the lock."""
        t0 = time.perf_counter()
        c = self.config
        r3 = c.block_resolution**3
        with self.lock:
            hm = self.vbg.hashmap()
            bufs = hm.active_buf_indices().cpu().numpy().astype(np.int64)
            keys = hm.key_tensor().cpu().numpy()[bufs]
            tsdf, weight, color = (
                self.vbg.attribute(name).cpu().numpy().reshape(-1, r3 * ch)[bufs].reshape(-1, ch)
                for name, ch in (("tsdf", 1), ("weight", 1), ("color", 3))
            )
            frames = self.frames
            params = self._raycast_params()
        lut, lo = block_lut(keys, np.arange(len(bufs), dtype=np.int64))
        return TSDFSnapshot(
            lut=lut,
            lo=lo,
            tsdf=np.ascontiguousarray(tsdf.reshape(-1)),
            weight=np.ascontiguousarray(weight.reshape(-1)),
            color=np.ascontiguousarray(color),
            params=params,
            frames=frames,
            copy_s=time.perf_counter() - t0,
        )

    def _raycast_open3d(self, K: Intrinsics, T_world_cam: F64) -> RaycastResult:
        """Open3D's ``ray_cast`` (the CUDA path; on the CPU its range map can overflow, see ``_raycast.py``)."""
        c = self.config
        try:
            with self.lock:
                keys = self._active_keys()
                if keys.shape[0] == 0:
                    z = np.zeros((K.height, K.width), np.float32)
                    return RaycastResult(depth=z, color=np.zeros((*z.shape, 3), np.float32), weight=z)
                r = self.vbg.ray_cast(
                    keys,
                    self._K(K),
                    self._extrinsic(T_world_cam),
                    K.width,
                    K.height,
                    ["depth", "color", "index", "interp_ratio", "mask"],
                    1.0,
                    c.depth_min,
                    c.depth_max,
                    c.raycast_weight_threshold,
                    c.trunc_voxels,
                    self._range_factor(K),
                )
                w_all = _torch(self.vbg.attribute("weight")).reshape(-1)
                idx = _torch(r["index"]).reshape(-1)
                wv = w_all[idx].reshape(tuple(r["index"].shape)).cpu().numpy()
                ratio = r["interp_ratio"].cpu().numpy()
                mask = r["mask"].cpu().numpy()
                depth = r["depth"].cpu().numpy()[:, :, 0].astype(np.float32)
                color = np.clip(r["color"].cpu().numpy(), 0, 1).astype(np.float32)
        except RuntimeError as exc:
            raise FusionError(f"Open3D raycast failed: {exc}") from exc
        weight = np.sum(np.where(mask, ratio * wv, 0), axis=2).astype(np.float32)
        valid = np.isfinite(depth) & (depth > 0)
        depth = np.where(valid, depth, 0).astype(np.float32)
        return RaycastResult(
            depth=depth, color=np.where(valid[..., None], color, 0).astype(np.float32), weight=weight * valid
        )

    @staticmethod
    def _range_factor(K: Intrinsics) -> int:
        """Range-map down-sampling: Open3D's default 8, smaller for small images (with 8 a tiny range map
        under-allocates its fragment buffer: empty renders or a stall)."""
        side = min(K.width, K.height)
        # from 120 px up Open3D's default is reliable; smaller factors there crash intermittently
        # (segfault / malloc abort in ray_cast, seen at 160x120 and 320x240)
        return 8 if side >= 120 else int(max(1, min(8, side // 60)))

    def extract_mesh(self) -> o3d.geometry.TriangleMesh:
        with self.lock:
            try:
                mesh = self.vbg.extract_triangle_mesh(self.config.raycast_weight_threshold)
            except RuntimeError as exc:
                raise FusionError(f"Open3D mesh extraction failed: {exc}") from exc
        legacy: o3d.geometry.TriangleMesh = mesh.to_legacy()
        return legacy

    def surface_points(self) -> tuple[F64, F64]:
        """Points [N, 3] and colours [N, 3] of the zero crossing (for bounds and seeding)."""
        with self.lock:
            pc = self.vbg.extract_point_cloud(self.config.raycast_weight_threshold)
        if "positions" not in pc.point or pc.point.positions.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        pts = pc.point.positions.cpu().numpy().astype(np.float64)
        cols = (
            pc.point.colors.cpu().numpy().astype(np.float64) if "colors" in pc.point else np.zeros_like(pts)
        )
        return pts, cols

    def surface_positions(self) -> F64:
        """``[N, 3]`` the positions of ``surface_points`` (Open3D's ``extract_point_cloud``: the TSDF's
        zero crossings between neighbouring voxels whose weight is above ``raycast_weight_threshold``),
        without their colours, by the compiled kernel on the grid's own buffers (CPU; elsewhere Open3D's
        extraction): the same points (its order aside), for the map's bounds (``Mapper.scene_model``), at
        a fraction of the extraction's cost and time under the lock."""
        if self._tdev != "cpu":
            return self.surface_points()[0]
        c = self.config
        with self.lock:
            hm = self.vbg.hashmap()
            bufs = hm.active_buf_indices().cpu().numpy().astype(np.int64)
            keys = hm.key_tensor().cpu().numpy()[bufs]
            lut, lo = self._block_table()
            tsdf, weight, _ = self._buffers()
            out: F64 = surface_crossings(
                keys,
                bufs,
                lut,
                lo,
                tsdf,
                weight,
                c.raycast_weight_threshold,
                c.block_resolution,
                c.voxel_size,
            )
        return out

    def _voxels(self, points: F32) -> tuple[np.ndarray, np.ndarray]:
        """Flat voxel index [M] of the voxel nearest to each point and whether its block exists [M]
        (call under ``self.lock``)."""
        c = self.config
        R = c.block_resolution
        vox = np.round(np.asarray(points, dtype=np.float64).reshape(-1, 3) / c.voxel_size).astype(np.int64)
        if vox.shape[0] == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
        block = np.floor_divide(vox, R)
        local = vox - block * R
        buf, found = self.vbg.hashmap().find(o3c.Tensor.from_numpy(block.astype(np.int32)).to(self.device))
        b = buf.cpu().numpy().astype(np.int64)
        ok = found.cpu().numpy().astype(bool)
        flat = b * R**3 + local[:, 0] + local[:, 1] * R + local[:, 2] * R * R
        return np.where(ok, flat, 0), ok

    def sdf_at(self, points: F32) -> tuple[F32, F32]:
        """TSDF value (in units of the truncation, [-1, 1]) and weight at the voxel nearest to each of
        ``points`` [M, 3] (world). Unallocated voxels give (1, 0)."""
        with self.lock:
            flat, ok = self._voxels(points)
            tsdf = _torch(self.vbg.attribute("tsdf")).reshape(-1).cpu().numpy()
            wgt = _torch(self.vbg.attribute("weight")).reshape(-1).cpu().numpy()
            t = np.where(ok, tsdf[flat], 1.0).astype(np.float32)
            w = np.where(ok, wgt[flat], 0.0).astype(np.float32)
        return t, w

    def color_at(self, points: F32) -> tuple[F32, F32]:
        """Fused colour (sRGB in [0, 1], the weighted mean over every view that saw the voxel) [M, 3] and
        weight [M] at the voxel nearest to each of ``points`` [M, 3] (world). Unallocated: (0, 0)."""
        with self.lock:
            flat, ok = self._voxels(points)
            col = _torch(self.vbg.attribute("color")).reshape(-1, 3)
            wgt = _torch(self.vbg.attribute("weight")).reshape(-1)
            idx = torch.from_numpy(flat).to(col.device)
            c = col.index_select(0, idx).cpu().numpy().astype(np.float32) / 255.0
            w = wgt.index_select(0, idx).cpu().numpy().astype(np.float32)
        c = np.where(ok[:, None], np.clip(c, 0.0, 1.0), 0.0).astype(np.float32)
        w = np.where(ok, w, 0.0).astype(np.float32)
        return c, w

    def _active_keys(self) -> o3c.Tensor:
        hm = self.vbg.hashmap()
        return hm.key_tensor()[hm.active_buf_indices()]

    def active_blocks(self) -> int:
        with self.lock:
            return int(self.vbg.hashmap().size())


class TSDFSnapshot:
    """A frozen copy of a ``TSDFFusion`` map (``TSDFFusion.snapshot()``): its active blocks' voxels packed
    in block order, their block table, the raycast parameters and the generation (frames fused) at the
    copy. ``raycast`` renders through the same compiled raycaster as the live map's CPU path, so it shows
    exactly what the map showed when it was taken, however many frames the map fuses after. Nothing
    writes its buffers (they are not flagged read-only: numba would compile the raycaster again for
    read-only arrays), so any thread may render it."""

    __slots__ = ("color", "copy_s", "frames", "lo", "lut", "params", "tsdf", "weight")

    def __init__(
        self,
        *,
        lut: np.ndarray,
        lo: np.ndarray,
        tsdf: np.ndarray,
        weight: np.ndarray,
        color: np.ndarray,
        params: tuple[float, float, float, float, float, int],
        frames: int,
        copy_s: float = 0.0,
    ) -> None:
        n = tsdf.shape[0]
        if weight.shape != (n,) or color.shape != (n, 3) or tsdf.ndim != 1:
            raise FusionError(
                f"snapshot buffers disagree: tsdf {tsdf.shape}, weight {weight.shape}, color {color.shape}"
            )
        if frames < 0:
            raise FusionError(f"snapshot frames must be >= 0, got {frames}")
        self.lut, self.lo, self.tsdf, self.weight, self.color = lut, lo, tsdf, weight, color
        self.params = params
        self.frames = frames  # the map's generation when the copy was taken
        self.copy_s = copy_s  # how long the copy took (under the map's lock)

    @property
    def blocks(self) -> int:
        return int((self.lut >= 0).sum())

    @property
    def nbytes(self) -> int:
        """Bytes held: the voxel buffers and the block table."""
        return int(self.tsdf.nbytes + self.weight.nbytes + self.color.nbytes + self.lut.nbytes)

    def raycast(
        self, K: Intrinsics, T_world_cam: F64, prior: tuple[F32, float] | None = None
    ) -> RaycastResult:
        """Depth, colour and TSDF weight of the frozen surface seen from ``T_world_cam`` at ``K``'s size
        (``TSDFFusion.raycast``'s compiled path; ``prior`` likewise)."""
        depth, color, weight = raycast_grid(
            self.lut,
            self.lo,
            self.tsdf,
            self.weight,
            self.color,
            np.asarray(T_world_cam, np.float64),
            (K.fx, K.fy, K.cx, K.cy),
            (K.width, K.height),
            self.params,
            prior=prior,
        )
        return RaycastResult(depth=depth, color=color, weight=weight)
