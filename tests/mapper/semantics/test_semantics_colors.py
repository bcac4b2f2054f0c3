"""The colour attribute from the fused TSDF voxels (mapper/semantics/_colors.py): a wall seen under
changing shading and with a specular highlight in some views is named by its own colour; the fused
lookup (``TSDFFusion.color_at``) is the views' weighted mean; no fused voxels: the frames decide."""

from __future__ import annotations

import numpy as np
import pytest

from mapper import FusionConfig, TSDFFusion
from mapper.datasets import Intrinsics
from mapper.semantics._colors import ColorSampler, fused_color, object_color
from scene_model import COLOR_TABLE

K = Intrinsics(width=64, height=48, fx=50.0, fy=50.0, cx=31.5, cy=23.5)


def _wall(rgb: tuple[float, float, float], views: int = 8, seed: int = 0) -> TSDFFusion:
    """A wall 1 m in front of the camera, fused from ``views`` frames, each shaded by a random factor
    (0.55-1.1) and every third one with a near-white highlight over a quarter of the image."""
    rng = np.random.default_rng(seed)
    fu = TSDFFusion(FusionConfig(voxel_size=0.02, device="CPU:0"))
    depth = np.full((K.height, K.width), 1.0, dtype=np.float32)
    for v in range(views):
        shade = rng.uniform(0.55, 1.1)
        img = np.clip(np.array(rgb) * shade, 0, 1)
        color = np.broadcast_to(np.round(img * 255), (K.height, K.width, 3)).astype(np.uint8).copy()
        if v % 3 == 0:
            color[: K.height // 2, : K.width // 2] = 245
        T = np.eye(4)
        T[0, 3] = 0.01 * v  # a slightly different pose each view
        fu.integrate(depth, color, K, T)
    return fu


def _wall_points() -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(-0.25, 0.25, 30), np.linspace(-0.2, 0.2, 24))
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 1.0)], axis=1)


@pytest.mark.parametrize("name", ["red", "green", "blue", "yellow", "brown", "white", "black", "grey"])
def test_fused_colour_names_the_surface_under_shading_and_highlights(name: str) -> None:
    fu = _wall(COLOR_TABLE[name])
    att = fused_color(fu, _wall_points())
    assert att is not None and att.samples >= 8
    assert att.name == name, att


def test_color_at_is_the_views_weighted_mean() -> None:
    """Away from the highlights every view saw the same (shaded) colour at the same depth, so the fused
    voxel colour is the plain mean of the views' colours."""
    rgb = (0.78, 0.12, 0.12)
    fu = _wall(rgb)
    rng = np.random.default_rng(0)
    frames = [np.round(np.clip(np.array(rgb) * rng.uniform(0.55, 1.1), 0, 1) * 255) / 255 for _ in range(8)]
    want = np.mean(frames, axis=0)
    xs, ys = np.meshgrid(np.linspace(0.12, 0.22, 6), np.linspace(0.06, 0.16, 6))
    pts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 1.0)], axis=1).astype(np.float32)
    got, w = fu.color_at(pts)
    assert (w > 0).all()
    assert np.abs(got - want).max() < 0.01
    c, w = fu.color_at(np.zeros((0, 3), dtype=np.float32))
    assert c.shape == (0, 3) and w.shape == (0,)


def test_no_fused_voxels_fall_back_to_the_frames() -> None:
    fu = _wall((0.15, 0.3, 0.8), views=2)
    far = _wall_points() + np.array([0.0, 0.0, 5.0])  # nowhere near the fused wall
    assert fused_color(fu, far) is None
    sampler = ColorSampler()
    px = np.broadcast_to(np.array([200, 30, 30], dtype=np.uint8), (8, 8, 3)).copy()
    sampler.add_view(7, px, np.ones((8, 8), dtype=bool))
    att = object_color(7, sampler, fu, lambda _i: far)
    assert att is not None and att.name == "red"  # the frames' samples decide
    att = object_color(7, sampler, fu, lambda _i: _wall_points())
    assert att is not None and att.name == "blue"  # the fused voxels win where they exist
