"""Procedural RGB-D renderer: a :class:`scene_model.SceneLayout` raycast with Open3D along a trajectory.

Produces colour, depth (optionally with a depth-dependent noise model), instance masks (layout id + 1,
0 = room) and exact ``T_world_cam``. Shading is view-independent (Lambert with a fixed light) so every
view of a surface point agrees, as a TSDF assumes. Textures are procedural functions of the 3D hit point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import open3d as o3d
from pydantic import BaseModel, ConfigDict, Field

from scene_model import LayoutObject, Primitive, SceneLayout

from .._errors import DatasetError
from .._geometry import look_at
from ._frame import F32, F64, I32, U8, Frame, Intrinsics, PoseSample, SequenceDataset

DEFAULT_LAYOUT = "livingroom"


def bundled_layout(name: str = DEFAULT_LAYOUT) -> SceneLayout:
    """A layout shipped as package data in ``mapper/data/<name>.json``."""
    ref = resources.files("mapper").joinpath("data", f"{name}.json")
    if not ref.is_file():
        raise DatasetError("layout", f"no bundled layout named {name!r}")
    return SceneLayout.model_validate_json(ref.read_text())


class DepthNoise(BaseModel):
    """Depth-dependent Gaussian noise ``sigma(z) = sigma0 + k2 * z^2`` (D455-like), then quantised."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sigma0: float = Field(default=0.001, ge=0)
    k2: float = Field(default=0.0025, ge=0)
    quantum: float = Field(default=0.001, ge=0, description="depth quantisation step, metres")


class OrbitTrajectory(BaseModel):
    """Camera circling the room centre, looking at a point above the floor."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    frames: int = Field(default=240, gt=0)
    radius_fraction: float = Field(default=0.6, gt=0, lt=1, description="of the room's smaller half-size")
    height: float = Field(default=1.4, description="above the floor, metres")
    target_height: float = Field(default=0.6)
    revolutions: float = Field(default=1.0, gt=0)
    bob: float = Field(default=0.1, ge=0, description="vertical oscillation amplitude, metres")
    fps: float = Field(default=30.0, gt=0)

    def poses(self, layout: SceneLayout) -> list[F64]:
        cx, cy, _ = layout.room.center
        r = self.radius_fraction * min(layout.room.size[0], layout.room.size[1]) / 2
        out = []
        for i in range(self.frames):
            a = 2 * math.pi * self.revolutions * i / self.frames
            z = layout.floor_z + self.height + self.bob * math.sin(3 * a)
            eye = np.array([cx + r * math.cos(a), cy + r * math.sin(a), z])
            # look across the room, slightly ahead of the radial direction, so views overlap smoothly
            tgt = np.array(
                [cx - 0.5 * r * math.cos(a + 0.6), cy - 0.5 * r * math.sin(a + 0.6), self.target_height]
            )
            out.append(look_at(eye, tgt))
        return out


def _object_mesh(obj: LayoutObject) -> o3d.geometry.TriangleMesh:
    sx, sy, sz = obj.size
    if obj.primitive is Primitive.BOX:
        m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
        m.translate((-sx / 2, -sy / 2, -sz / 2))
    elif obj.primitive is Primitive.CYLINDER:
        m = o3d.geometry.TriangleMesh.create_cylinder(radius=sx / 2, height=sz, resolution=32)
    else:
        m = o3d.geometry.TriangleMesh.create_sphere(radius=sx / 2, resolution=20)
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    m.rotate(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), center=(0, 0, 0))
    m.translate(obj.center)
    return m


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    out: np.ndarray = ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65535.0
    return out


def value_noise(p: F64, cell: float, seed: int) -> F64:
    """Trilinear value noise in [0, 1] at points ``p`` [N, 3]."""
    q = p / cell
    i0 = np.floor(q).astype(np.int64)
    f = q - i0
    out = np.zeros(len(p))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (
                    (f[:, 0] if dx else 1 - f[:, 0])
                    * (f[:, 1] if dy else 1 - f[:, 1])
                    * (f[:, 2] if dz else 1 - f[:, 2])
                )
                out += w * _hash3(i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz, seed)
    return out


def _texture(kind: str, base: F64, p: F64, seed: int) -> F64:
    """Albedo [N, 3] for hit points ``p`` [N, 3]."""
    if kind == "checker":
        k = np.floor(p / 0.15).astype(np.int64).sum(1) % 2
        f = np.where(k == 0, 1.0, 0.6)
    elif kind == "noise":
        f = 0.55 + 0.3 * value_noise(p, 0.12, seed) + 0.15 * value_noise(p, 0.03, seed + 1)
    else:
        f = np.ones(len(p))
    return np.clip(base[None, :] * f[:, None], 0, 1)


class SyntheticRenderer:
    """Raycasts a layout. Geometry id 0 is the room; ids 1.. are ``layout.objects`` in order."""

    LIGHT = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])

    def __init__(self, layout: SceneLayout) -> None:
        self.layout = layout
        self.scene = o3d.t.geometry.RaycastingScene()
        lo, hi = np.array(layout.room.min), np.array(layout.room.max)
        room = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
        room.translate(lo)
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(room))
        for obj in layout.objects:
            self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(_object_mesh(obj)))
        self._instance_of_geom = np.array([0] + [o.id + 1 for o in layout.objects], dtype=np.int32)

    def render(self, K: Intrinsics, T_world_cam: F64) -> tuple[U8, F32, I32]:
        """Colour [H, W, 3] uint8 sRGB, depth [H, W] float32 metres (z), instance [H, W] int32."""
        h, w = K.height, K.width
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        d_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1).reshape(-1, 3)
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        d_world = d_cam @ R.T
        rays = np.concatenate([np.broadcast_to(t, d_world.shape), d_world], 1).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        t_hit = ans["t_hit"].numpy().astype(np.float64)  # ray length in units of d (d has z_cam = 1)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        normal = ans["primitive_normals"].numpy().astype(np.float64)
        hit = np.isfinite(t_hit)
        depth = np.where(hit, t_hit, 0.0)
        p = t[None, :] + d_world * depth[:, None]
        albedo = np.zeros((len(p), 3))
        room = hit & (gid == 0)
        floor = room & (p[:, 2] < self.layout.floor_z + 1e-3)
        albedo[floor] = _texture("noise", np.array(self.layout.floor_color), p[floor], 7)
        wall = room & ~floor
        albedo[wall] = _texture("noise", np.array(self.layout.wall_color), p[wall] * 0.5, 11)
        for k, obj in enumerate(self.layout.objects, start=1):
            m = hit & (gid == k)
            if m.any():
                albedo[m] = _texture(obj.texture, np.array(obj.color), p[m], 100 + obj.id)
        shade = 0.55 + 0.45 * np.abs(normal @ self.LIGHT)
        lin = np.clip(albedo * shade[:, None], 0, 1)
        srgb = np.where(hit[:, None], lin ** (1 / 2.2), 0.0)
        color = np.round(srgb * 255).astype(np.uint8).reshape(h, w, 3)
        inst = np.where(hit, self._instance_of_geom[np.clip(gid, 0, len(self._instance_of_geom) - 1)], 0)
        return color, depth.astype(np.float32).reshape(h, w), inst.astype(np.int32).reshape(h, w)


class SyntheticDataset(SequenceDataset):
    """The embedded default dataset: a layout rendered along a trajectory, with exact poses."""

    def __init__(
        self,
        layout: SceneLayout | str | Path | None = None,
        intrinsics: Intrinsics | None = None,
        trajectory: OrbitTrajectory | Sequence[F64] | None = None,
        noise: DepthNoise | None = None,
        fps: float = 30.0,
        seed: int = 0,
    ) -> None:
        if layout is None:
            layout = bundled_layout()
        elif not isinstance(layout, SceneLayout):
            path = Path(layout)
            layout = SceneLayout.load(path) if path.suffix == ".json" else bundled_layout(str(layout))
        self.layout = layout
        self.name = f"synthetic-{layout.name}"
        self.intrinsics = intrinsics or Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5)
        trajectory = OrbitTrajectory() if trajectory is None else trajectory
        if isinstance(trajectory, OrbitTrajectory):
            fps = trajectory.fps
            self._poses = trajectory.poses(layout)
        else:
            self._poses = [np.asarray(T, dtype=np.float64) for T in trajectory]
        self.fps = fps
        self.noise = noise
        self.seed = seed
        self._renderer: SyntheticRenderer | None = None

    @property
    def renderer(self) -> SyntheticRenderer:
        if self._renderer is None:
            self._renderer = SyntheticRenderer(self.layout)
        return self._renderer

    def __len__(self) -> int:
        return len(self._poses)

    def _load(self, index: int) -> Frame:
        T = self._poses[index]
        color, depth, inst = self.renderer.render(self.intrinsics, T)
        if self.noise is not None:
            rng = np.random.default_rng(self.seed * 100003 + index)
            sigma = self.noise.sigma0 + self.noise.k2 * depth.astype(np.float64) ** 2
            noisy = depth + rng.normal(size=depth.shape) * sigma
            if self.noise.quantum > 0:
                noisy = np.round(noisy / self.noise.quantum) * self.noise.quantum
            depth = np.where(depth > 0, np.maximum(noisy, 0), 0).astype(np.float32)
        return Frame(
            index=index,
            timestamp=index / self.fps,
            color=color,
            depth=depth,
            intrinsics=self.intrinsics,
            T_world_cam=T,
            instance=inst,
        )

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        return [PoseSample(timestamp=i / self.fps, T=T) for i, T in enumerate(self._poses)]
