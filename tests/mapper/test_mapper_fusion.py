from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial import cKDTree

from mapper import ConfigError, FusionConfig, FusionError, NoiseModel, TSDFFusion
from mapper.datasets import Intrinsics, SyntheticDataset


def _grid_values(f: TSDFFusion, keys: object) -> dict[str, np.ndarray]:
    buf, found = f.vbg.hashmap().find(keys)
    assert bool(found.cpu().numpy().all())
    return {n: f.vbg.attribute(n)[buf].cpu().numpy() for n in ("tsdf", "weight", "color")}


def test_torch_integration_matches_open3d_native(tiny_synthetic: SyntheticDataset) -> None:
    native = TSDFFusion(FusionConfig(weighting="uniform", voxel_size=0.05, device="CPU:0"))
    ours = TSDFFusion(FusionConfig(weighting="noise", voxel_size=0.05, device="CPU:0", pixel_rule="floor"))
    for i in (0, 3, 6):
        f = tiny_synthetic[i]
        assert f.T_world_cam is not None
        native.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        ours.integrate_reference_uniform(f.depth, f.color, f.intrinsics, f.T_world_cam)
    keys = native._active_keys()
    assert keys.shape[0] == ours.active_blocks() > 0
    a, b = _grid_values(native, keys), _grid_values(ours, keys)
    np.testing.assert_array_equal(a["weight"], b["weight"])
    observed = a["weight"].reshape(-1) > 0
    dt = np.abs(a["tsdf"] - b["tsdf"]).reshape(-1)[observed]
    dc = np.abs(a["color"] - b["color"]).reshape(-1, 3)[observed]
    # identical update rule; a handful of voxels on pixel borders may round to the neighbouring pixel
    assert np.mean(dt > 1e-5) < 0.005 and np.percentile(dt, 99) < 1e-5
    assert np.mean(dc.max(1) > 1e-3) < 0.01


def test_noise_weight_model() -> None:
    n = NoiseModel()
    assert float(n.weight(4.0)) == pytest.approx(1.0)
    w = n.weight(np.array([0.5, 1.0, 2.0, 4.0]))
    assert np.all(np.diff(w) < 0)
    assert float(n.sigma(4.0)) == pytest.approx(0.001 + 0.0025 * 16)


def test_noise_weighted_fusion_prefers_near_observations(tiny_synthetic: SyntheticDataset) -> None:
    f = tiny_synthetic[0]
    assert f.T_world_cam is not None
    fu = TSDFFusion(FusionConfig(voxel_size=0.05, device="CPU:0"))
    fu.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    keys = fu._active_keys()
    w = _grid_values(fu, keys)["weight"].reshape(-1)
    w = w[w > 0]
    zmin, zmax = f.depth[f.depth > 0].min(), f.depth.max()
    lo, hi = NoiseModel().weight(zmax + 0.3), NoiseModel().weight(max(0.1, zmin - 0.3))
    assert w.min() >= lo * 0.99 and w.max() <= hi * 1.01
    assert w.max() / w.min() > 1.5  # depth-dependent, not uniform


def test_raycast_recovers_depth_and_colour(tiny_synthetic: SyntheticDataset) -> None:
    fu = TSDFFusion(FusionConfig(voxel_size=0.03, device="CPU:0"))
    for f in tiny_synthetic:
        assert f.T_world_cam is not None
        fu.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    f = tiny_synthetic[5]
    assert f.T_world_cam is not None
    r = fu.raycast(f.intrinsics, f.T_world_cam)
    both = (r.depth > 0) & (f.depth > 0)
    assert both.mean() > 0.8
    # 80x60 at 3 cm voxels: the fused TSDF itself spreads -4..+7 cm around the true surface at these big
    # pixels (5-95%, measured); the raycast follows its trilinear zero level (2.3 cm median error here,
    # 3.1 mm on ICL at 2 cm voxels, where Open3D's nearest-voxel rule gives 14.3 mm)
    assert np.median(np.abs(r.depth[both] - f.depth[both])) < 0.025
    assert np.mean(r.weight[both] > 0) > 0.95
    err = np.abs(r.color[both] - f.color[both] / 255.0).mean()
    assert err < 0.08
    # the zero crossing: the surface points' TSDF is ~0, a point 0.5 m in front of a wall is free space
    pts, _ = fu.surface_points()
    t, w = fu.sdf_at(pts[:200].astype(np.float32))
    assert np.median(np.abs(t)) < 0.35 and (w > 0).all()
    mesh = fu.extract_mesh()
    assert len(mesh.triangles) > 100


def test_integrate_rejects_bad_shapes(tiny_synthetic: SyntheticDataset) -> None:
    f = tiny_synthetic[0]
    assert f.T_world_cam is not None
    fu = TSDFFusion(FusionConfig(device="CPU:0"))
    with pytest.raises(FusionError, match="depth"):
        fu.integrate(f.depth[:10], f.color, f.intrinsics, f.T_world_cam)


def _assert_same_grid(a: TSDFFusion, b: TSDFFusion) -> None:
    keys = b._active_keys()
    assert keys.shape[0] == a.active_blocks() > 0
    va, vb = _grid_values(a, keys), _grid_values(b, keys)
    wa, wb = va["weight"].reshape(-1), vb["weight"].reshape(-1)
    observed = wb > 0
    assert observed.mean() > 0.1
    # same update rule in float32; the kernel's fast-math reciprocals move a few voxels on pixel borders to
    # the neighbouring pixel (then their tsdf / weight / colour differ in that one observation)
    dw = np.abs(wa - wb) / np.maximum(wb, 1e-6)
    dt = np.abs(va["tsdf"] - vb["tsdf"]).reshape(-1)[observed]
    dc = np.abs(va["color"] - vb["color"]).reshape(-1, 3)[observed]
    assert np.mean(dw > 1e-4) < 0.005 and np.mean((wa > 0) != observed) < 0.002
    assert np.mean(dt > 1e-4) < 0.005 and np.percentile(dt, 99) < 1e-4
    assert np.mean(dc.max(1) > 1e-2) < 0.01


def test_compiled_kernel_matches_torch_reference(tiny_synthetic: SyntheticDataset) -> None:
    """Noise-weighted: the numba kernel on the grid's buffers vs the torch path, frame by frame."""
    cfg = {"weighting": "noise", "voxel_size": 0.05, "device": "CPU:0"}
    ref = TSDFFusion(FusionConfig(kernel="torch", **cfg))  # type: ignore[arg-type]
    fast = TSDFFusion(FusionConfig(kernel="compiled", **cfg))  # type: ignore[arg-type]
    for i in (0, 2, 5, 8, 11):
        f = tiny_synthetic[i]
        assert f.T_world_cam is not None
        ref.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        fast.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    _assert_same_grid(fast, ref)
    w = _grid_values(fast, fast._active_keys())["weight"].reshape(-1)
    assert len(np.unique(np.round(w[w > 0], 3))) > 10  # really weighted (not one per observation)


def test_a_weight_cap_bounds_every_voxel_and_keeps_the_map_following_new_views(
    tiny_synthetic: SyntheticDataset,
) -> None:
    """``max_weight``: the kernel and the torch path agree, no voxel's weight passes the cap, and a new view
    moves a capped voxel's colour further than an uncapped one's (it weighs more against what was seen)."""
    cfg = {"weighting": "noise", "voxel_size": 0.05, "device": "CPU:0", "max_weight": 50.0}
    ref = TSDFFusion(FusionConfig(kernel="torch", **cfg))  # type: ignore[arg-type]
    fast = TSDFFusion(FusionConfig(kernel="compiled", **cfg))  # type: ignore[arg-type]
    free = TSDFFusion(FusionConfig(weighting="noise", voxel_size=0.05, device="CPU:0"))
    frames = [tiny_synthetic[i] for i in (0, 2, 5, 8, 11)]
    for f in frames:
        assert f.T_world_cam is not None
        for m in (ref, fast, free):
            m.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    _assert_same_grid(fast, ref)
    keys = fast._active_keys()
    w = _grid_values(fast, keys)["weight"].reshape(-1)
    wf = _grid_values(free, keys)["weight"].reshape(-1)
    assert w.max() <= 50.0 and wf.max() > 50.0 and np.any(w == np.float32(50.0))
    # a view of another colour: the capped map's colour moves toward it more where the uncapped one is heavy
    f = frames[-1]
    red = np.zeros_like(f.color)
    red[..., 0] = 255
    before = {id(m): _grid_values(m, keys)["color"].reshape(-1, 3).copy() for m in (fast, free)}
    for m in (fast, free):
        m.integrate(f.depth, red, f.intrinsics, f.T_world_cam)
    heavy = wf > 200.0
    assert heavy.sum() > 50
    moved = {
        id(m): np.abs(_grid_values(m, keys)["color"].reshape(-1, 3) - before[id(m)]).sum(1)[heavy]
        for m in (fast, free)
    }
    assert np.median(moved[id(fast)]) > 2 * np.median(moved[id(free)])
    with pytest.raises(ValidationError):
        FusionConfig(max_weight=float("nan"))
    with pytest.raises(ValidationError):
        FusionConfig(max_weight=0.5)
    with pytest.raises(ConfigError, match="max_weight"):
        TSDFFusion(FusionConfig(weighting="uniform", max_weight=10.0, device="CPU:0"))


def test_compiled_kernel_with_unit_weight_matches_open3d_native(tiny_synthetic: SyntheticDataset) -> None:
    native = TSDFFusion(FusionConfig(weighting="uniform", voxel_size=0.05, device="CPU:0"))
    fast = TSDFFusion(FusionConfig(weighting="noise", voxel_size=0.05, device="CPU:0", pixel_rule="floor"))
    for i in (0, 3, 6):
        f = tiny_synthetic[i]
        assert f.T_world_cam is not None
        native.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        fast.integrate_compiled_uniform(f.depth, f.color, f.intrinsics, f.T_world_cam)
    _assert_same_grid(fast, native)
    np.testing.assert_array_equal(np.unique(_grid_values(fast, fast._active_keys())["weight"]), [0, 1, 2, 3])


def test_compiled_block_selection_equals_open3d(tiny_synthetic: SyntheticDataset) -> None:
    import open3d as o3d
    import open3d.core as o3c

    fu = TSDFFusion(FusionConfig(voxel_size=0.05, device="CPU:0"))
    c = fu.config
    for i in (0, 4, 9):
        f = tiny_synthetic[i]
        assert f.T_world_cam is not None
        d = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(f.depth)))
        ref = fu.vbg.compute_unique_block_coordinates(
            d, fu._K(f.intrinsics), fu._extrinsic(f.T_world_cam), 1.0, c.depth_max, c.trunc_voxels
        ).numpy()
        ours = fu.touched_blocks(f.depth, f.intrinsics, f.T_world_cam)
        assert ours.dtype == np.int32 and len(ours) > 10
        assert set(map(tuple, ours.tolist())) == set(map(tuple, ref.tolist()))
    empty = np.zeros_like(tiny_synthetic[0].depth)
    assert len(fu.touched_blocks(empty, tiny_synthetic[0].intrinsics, np.eye(4))) == 0


def test_compiled_surface_positions_equal_open3ds_extracted_points(tiny_synthetic: SyntheticDataset) -> None:
    """``TSDFFusion.surface_positions`` (compiled, the map's bounds in ``Mapper.scene_model``): the points
    of Open3D's ``extract_point_cloud`` (``surface_points``), as a set, at two voxel sizes and weight
    thresholds (0: the allocated voxels no view reached have weight 0 and are not surface); crossings
    across block faces included (the 8-voxel blocks of a 3 cm grid put many on faces)."""
    for voxel, wmin in ((0.05, 0.01), (0.03, 0.01), (0.03, 0.0)):
        f = TSDFFusion(FusionConfig(voxel_size=voxel, device="CPU:0", raycast_weight_threshold=wmin))
        assert f.surface_positions().shape == (0, 3)  # an empty map
        for i in range(0, 12, 2):
            fr = tiny_synthetic[i]
            assert fr.T_world_cam is not None
            f.integrate(fr.depth, fr.color, fr.intrinsics, fr.T_world_cam)
        fast = f.surface_positions()
        ref, _ = f.surface_points()
        assert fast.dtype == np.float64 and len(fast) > 1000
        assert fast.shape == ref.shape
        for a, b in ((fast, ref), (ref, fast)):  # each point's nearest in the other set is it
            d, _ = cKDTree(b).query(a, k=1)
            assert d.max() < 1e-5


def _card_scene(K: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grey wall 1.2 m in front of the camera and a red card 0.2 m square at 0.9 m, its edges off the
    pixel grid: depth, colour and the card's mask, ray-traced through each pixel's centre (integer u, v)."""
    u, v = np.meshgrid(np.arange(K.width, dtype=np.float64), np.arange(K.height, dtype=np.float64))
    x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy  # the ray through the pixel's centre, z = 1
    card = (np.abs(x * 0.9 - 0.013) <= 0.1) & (np.abs(y * 0.9 + 0.007) <= 0.1)
    depth = np.where(card, 0.9, 1.2).astype(np.float32)
    color = np.full((K.height, K.width, 3), 128, np.uint8)
    color[card] = (255, 0, 0)
    return depth, color, card


@pytest.mark.parametrize("kernel", ["compiled", "torch"])
def test_a_fused_view_keeps_its_silhouettes_where_its_pixels_put_them(kernel: str) -> None:
    """A voxel takes the pixel whose centre is nearest its projection (``pixel_rule='nearest'``), as the
    raycaster and the renderers put pixel centres: a view fused and raycast from its own pose shows the
    card where the view had it. Open3D's floor rule shifts it by half a pixel in u and v (a column and a
    row of wrong pixels on two sides of it, here 34 of its 81): the mis-registered silhouettes that kept small
    objects' re-observation quality down (issue #15)."""
    K = Intrinsics(width=48, height=36, fx=40.0, fy=40.0, cx=23.5, cy=17.5)
    depth, color, card = _card_scene(K)
    T = np.eye(4)
    wrong = {}
    for rule in ("nearest", "floor"):
        fu = TSDFFusion(
            FusionConfig(voxel_size=0.02, device="CPU:0", kernel=kernel, pixel_rule=rule)  # type: ignore[arg-type]
        )
        fu.integrate(depth, color, K, T)
        r = fu.raycast(K, T)
        seen = (r.depth > 0) & (r.depth < 1.05)
        assert (r.depth > 0).mean() > 0.8  # the wall, but at the frustum's edges
        wrong[rule] = int((seen != card).sum())
    assert card.sum() == 81
    assert wrong["nearest"] <= 4, wrong
    assert wrong["floor"] > 3 * max(wrong["nearest"], 3), wrong
    with pytest.raises(ConfigError, match="pixel_rule"):
        TSDFFusion(FusionConfig(weighting="uniform", pixel_rule="nearest", device="CPU:0"))
    assert TSDFFusion(FusionConfig(weighting="uniform", device="CPU:0")).pixel_rule == "floor"
