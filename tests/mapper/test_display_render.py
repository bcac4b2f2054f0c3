"""The display renderer (remote stereo's CPU path) against its slow references: the dense per-pixel
reference on small views and the tile rasterizer on a room-sized cloud."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mapper import RasterizerError
from mapper.datasets import Intrinsics
from mapper.gaussians import (
    Camera,
    DisplayModel,
    GaussianParams,
    render_dense_reference,
    render_display,
    render_tiled,
)

K_TILES = Intrinsics(width=37, height=29, fx=30, fy=30, cx=18.0, cy=14.5)  # ragged tiles


def _params(n: int, degree: int = 0, seed: int = 0, opacity: float | None = None) -> GaussianParams:
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * 0.3 + torch.tensor([0.0, 0.0, 2.0])
    op = torch.rand(n, generator=g) * 0.9 + 0.05 if opacity is None else torch.full((n,), opacity)
    return GaussianParams(
        means=means,
        scales=torch.rand(n, 3, generator=g) * 0.12 + 0.02,
        quats=torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=1),
        opacities=op,
        sh=torch.rand(n, (degree + 1) ** 2, 3, generator=g) * 0.5,
        sh_degree=degree,
    )


def _cam(K: Intrinsics, t: tuple[float, float, float] = (0.05, -0.02, 0.1), yaw: float = 0.0) -> Camera:
    T = torch.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    T[:3, 3] = torch.tensor(t)
    return Camera(K=K, T_cam_world=T)


@pytest.mark.parametrize(("degree", "opacity", "yaw"), [(0, None, 0.0), (3, None, 0.3), (0, 0.999, -0.2)])
def test_display_matches_dense_reference(degree: int, opacity: float | None, yaw: float) -> None:
    g = _params(60, degree, seed=3, opacity=opacity)
    cam = _cam(K_TILES, yaw=yaw)
    bg = torch.rand(K_TILES.height, K_TILES.width, 3, generator=torch.Generator().manual_seed(1))
    ref = render_dense_reference(g, cam, bg).color.clamp(0, 1).numpy()
    exact = render_display(DisplayModel.of(g), cam, bg.numpy(), t_min=0.0)
    assert exact.dtype == np.uint8 and exact.shape == (K_TILES.height, K_TILES.width, 3)
    # uint8 rounding only
    assert np.abs(exact / 255.0 - ref).max() <= 0.5 / 255 + 1e-4
    # early termination: what the skipped Gaussians could add is bounded by t_min per pixel
    early = render_display(DisplayModel.of(g), cam, bg.numpy())
    assert np.abs(early / 255.0 - ref).max() <= 0.5 / 255 + 2e-4


def test_compositing_in_chunks_gives_the_same_image_and_calls_between_per_chunk() -> None:
    from mapper import RasterizerError

    g = _params(60, 0, seed=4)
    cam = _cam(K_TILES)
    bg = np.random.default_rng(2).random((K_TILES.height, K_TILES.width, 3)).astype(np.float32)
    whole = render_display(DisplayModel.of(g), cam, bg)
    calls: list[int] = []
    parts = render_display(DisplayModel.of(g), cam, bg, between=lambda: calls.append(1), chunks=3)
    assert np.array_equal(whole, parts) and len(calls) == 3
    with pytest.raises(RasterizerError, match="chunks"):
        render_display(DisplayModel.of(g), cam, bg, chunks=0)
    # the projection in slices too: the same image, a call before each of ceil(60 / 7) slices
    calls.clear()
    sliced = render_display(
        DisplayModel.of(g), cam, bg, between=lambda: calls.append(1), chunks=3, project_chunk=7
    )
    assert np.array_equal(whole, sliced) and len(calls) == 9 + 3
    with pytest.raises(RasterizerError, match="project_chunk"):
        render_display(DisplayModel.of(g), cam, bg, project_chunk=0)


def test_display_matches_tiled_on_a_room_cloud() -> None:
    r = np.random.default_rng(0)
    n = 4000
    means = np.c_[r.uniform(0, 8, n), r.uniform(0, 6, n), r.uniform(0, 2.5, n)].astype(np.float32)
    q = r.normal(size=(n, 4)).astype(np.float32)
    g = GaussianParams(
        means=torch.from_numpy(means),
        scales=torch.from_numpy(r.uniform(0.01, 0.08, (n, 3)).astype(np.float32)),
        quats=torch.from_numpy(q / np.linalg.norm(q, axis=1, keepdims=True)),
        opacities=torch.from_numpy(r.uniform(0.05, 1.0, n).astype(np.float32)),
        sh=torch.from_numpy(r.normal(0, 0.6, (n, 1, 3)).astype(np.float32)),
    )
    K = Intrinsics(width=96, height=80, fx=48, fy=48, cx=47.5, cy=39.5)
    T = torch.eye(4)  # at (1, 3, 1.2) looking down +x: Gaussians in front, behind and across the near plane
    R = torch.tensor([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T[:3, :3] = R
    T[:3, 3] = -R @ torch.tensor([1.0, 3.0, 1.2])
    cam = Camera(K=K, T_cam_world=T)
    bg = np.full((K.height, K.width, 3), 0.08, np.float32)
    ref = render_tiled(g, cam, torch.from_numpy(bg)).color.clamp(0, 1).numpy()
    out = render_display(DisplayModel.of(g), cam, bg)
    diff = np.abs(out / 255.0 - ref)
    assert diff.max() <= 0.5 / 255 + 3e-4
    assert out.std() > 5  # not a blank frame


def test_display_empty_model_and_bad_inputs() -> None:
    g = _params(0)
    cam = _cam(K_TILES)
    bg = np.full((K_TILES.height, K_TILES.width, 3), 0.5, np.float32)
    out = render_display(DisplayModel.of(g), cam, bg)
    assert (out == 128).all()
    with pytest.raises(RasterizerError, match="background"):
        render_display(DisplayModel.of(_params(5)), cam, np.zeros((3, 3, 3), np.float32))
