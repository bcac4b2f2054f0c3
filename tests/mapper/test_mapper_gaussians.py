from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mapper import RasterizerError
from mapper.datasets import Intrinsics
from mapper.gaussians import (
    Camera,
    GaussianModel,
    GaussianParams,
    RenderOutput,
    eval_sh,
    render_dense_reference,
    render_sorted,
)

K = Intrinsics(width=20, height=15, fx=18, fy=18, cx=9.5, cy=7.0)


def _params(n: int, degree: int = 0, seed: int = 0) -> GaussianParams:
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * 0.3 + torch.tensor([0.0, 0.0, 2.0])
    return GaussianParams(
        means=means.requires_grad_(),
        scales=(torch.rand(n, 3, generator=g) * 0.12 + 0.02).requires_grad_(),
        quats=torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=1).requires_grad_(),
        opacities=(torch.rand(n, generator=g) * 0.9 + 0.05).requires_grad_(),
        sh=(torch.rand(n, (degree + 1) ** 2, 3, generator=g) * 0.5).requires_grad_(),
        sh_degree=degree,
    )


@pytest.mark.parametrize("degree", [0, 3])
def test_sorted_rasterizer_matches_dense_reference(degree: int) -> None:
    g = _params(30, degree)
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.05, -0.02, 0.1])
    cam = Camera(K=K, T_cam_world=T)
    bg = torch.rand(K.height, K.width, 3, generator=torch.Generator().manual_seed(1))
    fast, slow = render_sorted(g, cam, bg), render_dense_reference(g, cam, bg)
    torch.testing.assert_close(fast.color, slow.color, atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(fast.alpha, slow.alpha, atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(fast.depth, slow.depth, atol=5e-5, rtol=1e-4)
    assert torch.equal(fast.visible, slow.visible) and bool(fast.visible.any())
    assert 0.05 < float(fast.alpha.detach().mean()) < 0.99  # a real overlap case, not an empty image
    w = torch.rand(K.height, K.width, 3, generator=torch.Generator().manual_seed(2))
    leaves = [g.means, g.scales, g.quats, g.opacities, g.sh]
    ga = torch.autograd.grad((fast.color * w).sum(), leaves)
    gb = torch.autograd.grad((slow.color * w).sum(), leaves)
    for name, a, b in zip(["means", "scales", "quats", "opacities", "sh"], ga, gb, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-3, msg=name)
        assert float(a.detach().abs().sum()) > 0, name


def test_background_shows_through_and_empty_scene() -> None:
    g = _params(5)
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.0, 0.0, -5.0])  # everything behind the camera
    bg = torch.full((K.height, K.width, 3), 0.25)
    out = render_sorted(g, Camera(K=K, T_cam_world=T), bg)
    torch.testing.assert_close(out.color, bg)
    assert not bool(out.visible.any())


def test_rasterizer_checks_shapes() -> None:
    g = _params(4)
    bad = GaussianParams(means=g.means, scales=g.scales[:, :2], quats=g.quats, opacities=g.opacities, sh=g.sh)
    with pytest.raises(RasterizerError, match="scales"):
        render_sorted(bad, Camera(K=K, T_cam_world=torch.eye(4)))
    with pytest.raises(RasterizerError, match="background"):
        render_sorted(g, Camera(K=K, T_cam_world=torch.eye(4)), torch.zeros(3, 3, 3))


def test_sh_degree0_is_view_independent() -> None:
    sh = torch.rand(6, 16, 3)
    sh[:, 1:] = 0
    d1 = torch.nn.functional.normalize(torch.randn(6, 3), dim=1)
    d2 = torch.nn.functional.normalize(torch.randn(6, 3), dim=1)
    torch.testing.assert_close(eval_sh(3, sh, d1), eval_sh(3, sh, d2))
    sh[:, 5] = 1.0
    assert not torch.allclose(eval_sh(3, sh, d1), eval_sh(3, sh, d2))


@pytest.mark.parametrize("degree", [0, 3])
def test_ply_roundtrip(tmp_path: Path, degree: int) -> None:
    m = GaussianModel(sh_degree=degree)
    m.append(torch.randn(7, 3), torch.rand(7) * 0.05 + 0.01, torch.rand(7, 3), 0.4)
    m.sh_rest = torch.randn_like(m.sh_rest)
    m.quats = torch.nn.functional.normalize(torch.randn(7, 4), dim=1)
    path = tmp_path / "g.ply"
    m.save_ply(path)
    header = path.read_bytes().split(b"end_header\n")[0].decode()
    names = [ln.split()[-1] for ln in header.splitlines() if ln.startswith("property")]
    n_rest = 3 * ((degree + 1) ** 2 - 1)
    assert names[:9] == ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    assert names[9 : 9 + n_rest] == [f"f_rest_{i}" for i in range(n_rest)]
    assert names[9 + n_rest :] == [
        "opacity",
        "scale_0",
        "scale_1",
        "scale_2",
        "rot_0",
        "rot_1",
        "rot_2",
        "rot_3",
    ]
    back = GaussianModel.load_ply(path)
    assert back.sh_degree == degree and len(back) == 7
    for f in GaussianModel.FIELDS:
        torch.testing.assert_close(getattr(back, f), getattr(m, f))
    # activation conventions: logit opacity, log scales
    np.testing.assert_allclose(torch.sigmoid(back.opacity_logits).numpy(), 0.4, rtol=1e-5)


def test_ply_rejects_garbage(tmp_path: Path) -> None:
    from mapper import PlyError

    p = tmp_path / "x.ply"
    p.write_bytes(b"not a ply")
    with pytest.raises(PlyError, match="magic"):
        GaussianModel.load_ply(p)


K_TILES = Intrinsics(width=37, height=29, fx=30, fy=30, cx=18.0, cy=14.5)  # 3 x 2 tiles, ragged edges


@pytest.mark.parametrize(("degree", "opaque"), [(0, False), (3, False), (0, True)])
def test_tiled_rasterizer_matches_dense_reference(degree: int, opaque: bool) -> None:
    from mapper.gaussians import render_tiled

    g = _params(60, degree, seed=3)
    if opaque:  # opacities near 1: alpha hits the 0.99 clamp (no gradient through it)
        g = GaussianParams(
            means=g.means, scales=g.scales, quats=g.quats, sh=g.sh, sh_degree=degree,
            opacities=torch.full((60,), 0.999).requires_grad_(),
        )  # fmt: skip
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.05, -0.02, 0.1])
    cam = Camera(K=K_TILES, T_cam_world=T)
    bg = torch.rand(K_TILES.height, K_TILES.width, 3, generator=torch.Generator().manual_seed(1))
    fast, slow = render_tiled(g, cam, bg), render_dense_reference(g, cam, bg)
    torch.testing.assert_close(fast.color, slow.color, atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(fast.alpha, slow.alpha, atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(fast.depth, slow.depth, atol=5e-5, rtol=1e-4)
    assert torch.equal(fast.visible, slow.visible) and bool(fast.visible.any())
    assert 0.05 < float(fast.alpha.detach().mean()) < 0.995
    gen = torch.Generator().manual_seed(2)
    wc = torch.rand(K_TILES.height, K_TILES.width, 3, generator=gen)
    wa, wd = torch.rand(2, K_TILES.height, K_TILES.width, generator=gen)
    leaves = [g.means, g.scales, g.quats, g.opacities, g.sh]

    def objective(o: RenderOutput) -> torch.Tensor:
        return (o.color * wc).sum() + (o.alpha * wa).sum() + (o.depth * wd).sum()

    ga = torch.autograd.grad(objective(fast), leaves)
    gb = torch.autograd.grad(objective(slow), leaves)
    for name, a, b in zip(["means", "scales", "quats", "opacities", "sh"], ga, gb, strict=True):
        torch.testing.assert_close(a, b, atol=2e-4, rtol=1e-3, msg=name)
        if not (opaque and name == "opacities"):
            assert float(a.detach().abs().sum()) > 0, name


def test_tiled_rasterizer_empty_and_background() -> None:
    from mapper.gaussians import render_tiled

    g = _params(5)
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.0, 0.0, -5.0])
    bg = torch.full((K_TILES.height, K_TILES.width, 3), 0.25)
    out = render_tiled(g, Camera(K=K_TILES, T_cam_world=T), bg)
    torch.testing.assert_close(out.color, bg)
    assert not bool(out.visible.any())


def test_row_adam_matches_torch_adam_and_keeps_state() -> None:
    from mapper.gaussians._adam import RowAdam

    gen = torch.Generator().manual_seed(0)
    a = torch.randn(6, 3, generator=gen)
    b = a.clone().requires_grad_()
    ours = RowAdam(eps=1e-8)
    ours.extend(6)
    ref = torch.optim.Adam([b], lr=0.01, eps=1e-8)
    grads = [torch.randn(6, 3, generator=gen) for _ in range(5)]
    for g in grads:
        a.grad = g.clone()
        ours.step({"x": a}, torch.ones(6, dtype=torch.bool), {"x": 0.01})
        b.grad = g.clone()
        ref.step()
    torch.testing.assert_close(a, b.detach())
    # prune rows 1 and 4, add two: the kept rows continue exactly as torch's Adam on those rows would
    keep = torch.tensor([True, False, True, True, False, True])
    ours.keep(keep)
    ours.extend(2)
    a = torch.cat([a[keep], torch.zeros(2, 3)])
    g = torch.randn(6, 3, generator=gen)
    a.grad = g.clone()
    ours.step({"x": a}, torch.tensor([True, True, True, True, False, True]), {"x": 0.01})
    b.grad = torch.zeros(6, 3)
    b.grad[keep] = g[:4]
    ref.step()
    torch.testing.assert_close(a[:4], b.detach()[keep])
    assert torch.equal(a[4], torch.zeros(3))  # invisible row: not updated
    # a fresh row's first step is lr * sign(grad) (bias-corrected), whatever the others' step count
    torch.testing.assert_close(a[5], -0.01 * torch.sign(g[5]), atol=1e-6, rtol=1e-4)


def test_densify_clones_small_and_splits_large_keeping_adam_state() -> None:
    from mapper import FusionConfig, TSDFFusion
    from mapper.gaussians import GaussianConfig, GaussianMapper

    K_full = Intrinsics(width=64, height=48, fx=60, fy=60, cx=31.5, cy=23.5)
    cfg = GaussianConfig(render_width=32, render_height=24, split_scale=0.01, densify_grad=1e-3)
    gm = GaussianMapper(TSDFFusion(FusionConfig(block_count=64, device="CPU:0")), K_full, cfg)
    means = torch.tensor([[0.0, 0, 2], [0.1, 0, 2], [0.2, 0, 2], [0.3, 0, 2]])
    gm._append(means, torch.tensor([0.005, 0.005, 0.05, 0.05]), torch.full((4, 3), 0.5))
    gm._adam.extend(0)
    gm._adam.m["means"] = torch.arange(12.0).reshape(4, 3)
    gm._adam.v["means"] = torch.ones(4, 3)
    gm._adam.t[:] = 7
    # rows 0 (small) and 2 (large) have a high mean view-space gradient; 1 and 3 do not
    gm._grad_acc = torch.tensor([0.02, 1e-5, 0.02, 1e-5])
    gm._grad_cnt = torch.tensor([10.0, 10, 10, 10])
    added = gm.densify()
    m = gm.model
    assert added == 2 and len(m) == 6 and gm.stats.densified == 2
    # clone: an exact copy of row 0 with fresh Adam state; the parent keeps its state
    torch.testing.assert_close(m.means[4], means[0])
    torch.testing.assert_close(m.log_scales[4], m.log_scales[0])
    assert float(gm._adam.t[4]) == 0 and float(gm._adam.t[0]) == 7
    torch.testing.assert_close(gm._adam.m["means"][0], torch.tensor([0.0, 1, 2]))
    # split: row 2 and the new row 5 are children, scales / 1.6, near the parent, state reset
    s_parent = math.log(0.05)
    for r in (2, 5):
        torch.testing.assert_close(m.log_scales[r], torch.full((3,), s_parent - math.log(1.6)))
        assert float((m.means[r] - means[2]).norm()) < 0.05 * 4
        assert float(gm._adam.t[r]) == 0
    assert not torch.equal(m.means[2], m.means[5])
    # untouched rows keep parameters and Adam state
    torch.testing.assert_close(m.means[[1, 3]], means[[1, 3]])
    torch.testing.assert_close(gm._adam.m["means"][3], torch.tensor([9.0, 10, 11]))
    assert gm._grad_acc.shape == (6,) and float(gm._grad_cnt.sum()) == 0


@pytest.mark.parametrize("seed_far", [True, False])
def test_far_seeds_where_neither_tsdf_nor_depth_has_a_surface(seed_far: bool) -> None:
    from mapper import FusionConfig, TSDFFusion
    from mapper.gaussians import GaussianConfig, GaussianMapper, TrainView

    K_full = Intrinsics(width=32, height=24, fx=30, fy=30, cx=15.5, cy=11.5)
    cfg = GaussianConfig(render_width=16, render_height=12, seed_far=seed_far, far_depth=5.0)
    gm = GaussianMapper(TSDFFusion(FusionConfig(block_count=64, device="CPU:0")), K_full, cfg)
    h, w = 12, 16
    color = torch.full((h, w, 3), 0.8)
    valid = torch.zeros(h, w, dtype=torch.bool)
    valid[:, :8] = True  # left half: observed depth 2 m, TSDF hole; right half: no depth at all
    obs = torch.where(valid, torch.full((h, w), 2.0), torch.zeros(h, w))
    T = np.eye(4)
    view = TrainView(0, 0.0, T, color, valid, obs, torch.zeros(h, w, 3), torch.zeros(h, w), torch.zeros(h, w))
    n = gm._seed(view)
    z = gm.model.means[:, 2]
    u = gm.model.means[:, 0] / z * gm.K.fx + gm.K.cx
    assert int((z == 2.0).sum()) == 8 * h and bool((u[z == 2.0] < 7.5 + 1e-4).all())
    assert n == (16 if seed_far else 8) * h
    if seed_far:
        assert int((z == 5.0).sum()) == 8 * h and bool((u[z == 5.0] > 7.5).all())


def test_tiled_rasterizer_same_result_on_one_thread() -> None:
    from mapper.gaussians import render_tiled

    g = _params(40, seed=5)
    cam = Camera(K=K_TILES, T_cam_world=torch.eye(4))
    bg = torch.rand(K_TILES.height, K_TILES.width, 3, generator=torch.Generator().manual_seed(1))
    a, b = render_tiled(g, cam, bg, threads=1), render_tiled(g, cam, bg, threads=0)
    assert torch.equal(a.color, b.color) and torch.equal(a.visible, b.visible)
    ga = torch.autograd.grad(a.color.sum(), [g.means, g.opacities])
    gb = torch.autograd.grad(b.color.sum(), [g.means, g.opacities])
    for x, y in zip(ga, gb, strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("opaque", [False, True])
def test_removal_delta_matches_rendering_without_each_gaussian(opaque: bool) -> None:
    """The exact one-at-a-time removal effect (the guard's pruning rule) against re-rendering the dense
    reference without each Gaussian, on a ragged 3 x 2-tile image with overlaps, clamp and background."""
    from mapper.gaussians import removal_delta, removal_delta_reference

    g = _params(40, 0, seed=5)
    if opaque:
        g = GaussianParams(
            means=g.means, scales=g.scales, quats=g.quats, sh=g.sh,
            opacities=torch.full((40,), 0.995),
        )  # fmt: skip
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.05, -0.02, 0.1])
    cam = Camera(K=K_TILES, T_cam_world=T)
    gen = torch.Generator().manual_seed(4)
    bg = torch.rand(K_TILES.height, K_TILES.width, 3, generator=gen)
    # the target: the first half of the Gaussians over the background (the second half mostly hurts)
    half = GaussianParams(
        means=g.means[:20], scales=g.scales[:20], quats=g.quats[:20], opacities=g.opacities[:20],
        sh=g.sh[:20],
    )  # fmt: skip
    with torch.no_grad():
        target = render_dense_reference(half, cam, bg).color.clamp(0, 1)
    fast, pixels = removal_delta(g, cam, bg, target)
    slow = removal_delta_reference(g, cam, bg, target)
    torch.testing.assert_close(fast, slow, atol=2e-3, rtol=1e-3)
    assert bool((slow < -1e-3).any()) and bool((slow > 1e-3).any())  # both kinds of Gaussian present
    assert bool((pixels > 0).any()) and bool(((pixels == 0) == (slow.abs() < 1e-9)).all())
