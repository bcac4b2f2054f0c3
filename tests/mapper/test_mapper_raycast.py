"""Our compiled TSDF raycaster: against its own slow reference, against Open3D's ray_cast where that one is
safe, and the random-size sequence that crashed Open3D's (see ``mapper/_raycast.py``)."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from mapper import FusionConfig, TSDFFusion
from mapper._raycast import _march_rows_py, block_lut, march_args, raycast_grid
from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset

K160 = Intrinsics(width=160, height=120, fx=130.0, fy=130.0, cx=79.5, cy=59.5)


@pytest.fixture(scope="module")
def fused() -> tuple[TSDFFusion, SyntheticDataset]:
    ds = SyntheticDataset(intrinsics=K160, trajectory=OrbitTrajectory(frames=16, revolutions=16 / 240))
    fus = TSDFFusion(FusionConfig(voxel_size=0.04, weighting="uniform"))
    for f in ds:
        assert f.T_world_cam is not None
        fus.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    return fus, ds


def _scaled(K: Intrinsics, s: float) -> Intrinsics:
    return Intrinsics(
        width=int(K.width * s),
        height=int(K.height * s),
        fx=K.fx * s,
        fy=K.fy * s,
        cx=(K.cx + 0.5) * s - 0.5,
        cy=(K.cy + 0.5) * s - 0.5,
    )


def test_compiled_kernel_equals_the_python_reference(fused: tuple[TSDFFusion, SyntheticDataset]) -> None:
    fus, ds = fused
    K = _scaled(K160, 0.25)  # 40 x 30: the python march stays fast
    T = ds[5].T_world_cam
    assert T is not None
    c = fus.config
    hm = fus.vbg.hashmap()
    bufs = hm.active_buf_indices().numpy().astype(np.int64)
    lut, lo = block_lut(hm.key_tensor().numpy()[bufs], bufs)
    grids = (
        fus.vbg.attribute("tsdf").numpy().reshape(-1),
        fus.vbg.attribute("weight").numpy().reshape(-1),
        fus.vbg.attribute("color").numpy().reshape(-1, 3),
    )
    params = (
        c.voxel_size,
        fus.trunc,
        c.depth_min,
        c.depth_max,
        c.raycast_weight_threshold,
        c.block_resolution,
    )
    intr = (K.fx, K.fy, K.cx, K.cy)
    fast = raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params)
    slow = raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params, compiled=False)
    assert (fast[0] > 0).mean() > 0.8
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    # one row through the bare kernel function, as the threads call it
    row = tuple(np.zeros_like(a) for a in fast)
    _march_rows_py(12, 13, *march_args(lut, lo, *grids, T, intr, params, row))
    np.testing.assert_allclose(row[0][12], fast[0][12], atol=1e-5)
    # a depth prior 5 cm off the surface (none on the left quarter): the same on both kernels, and the
    # same hits as the full march (the window [p - 0.3, p + 0.3] holds the first surface)
    pd = np.where(fast[0] > 0, fast[0] + 0.05, 0).astype(np.float32)
    pd[:, : K.width // 4] = 0
    fast_p = raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params, prior=(pd, 0.3))
    slow_p = raycast_grid(
        lut, lo, *grids, T, intr, (K.width, K.height), params, compiled=False, prior=(pd, 0.3)
    )
    for a, b in zip(fast_p, slow_p, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    # the march starts elsewhere, so its samples fall elsewhere: the same surface within 1 cm on most pixels
    both = (fast_p[0] > 0) & (fast[0] > 0)
    assert (np.abs(fast_p[0] - fast[0])[both] < 0.01).mean() > 0.9
    assert both.sum() >= 0.95 * (fast[0] > 0).sum()
    # a prior far from any surface: nothing found where it is given, the full march elsewhere
    far = np.where(pd > 0, 40.0, 0).astype(np.float32)
    off = raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params, prior=(far, 0.3))
    assert not (off[0][far > 0] > 0).any()
    np.testing.assert_allclose(off[0][far == 0], fast[0][far == 0], atol=1e-5)
    # skipped pixels (p < 0) stay empty, the others are as before
    skip = pd.copy()
    skip[: K.height // 2] = -1
    sk = raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params, prior=(skip, 0.3))
    sk_py = raycast_grid(
        lut, lo, *grids, T, intr, (K.width, K.height), params, compiled=False, prior=(skip, 0.3)
    )
    assert not sk[0][: K.height // 2].any() and not sk[1][: K.height // 2].any()
    np.testing.assert_allclose(sk[0][K.height // 2 :], fast_p[0][K.height // 2 :], atol=1e-6)
    np.testing.assert_allclose(sk_py[0], sk[0], atol=1e-5)
    with pytest.raises(ValueError, match="prior"):
        raycast_grid(lut, lo, *grids, T, intr, (K.width, K.height), params, prior=(pd[1:], 0.3))


def test_matches_the_extracted_mesh_and_the_observed_colour(
    fused: tuple[TSDFFusion, SyntheticDataset],
) -> None:
    """Independent oracles: the marching-cubes mesh of the same TSDF (Open3D's RaycastingScene on it) and
    the frame that was fused. Open3D's own VoxelBlockGrid.ray_cast is not called: its first call on any
    grid overflows its range buffer ("allocated 25 fragments but needed 440")."""
    fus, ds = fused
    f = ds[9]
    T = f.T_world_cam
    assert T is not None
    ours = fus.raycast(K160, T)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(fus.extract_mesh()))
    u, v = np.meshgrid(np.arange(K160.width), np.arange(K160.height))
    d_cam = np.stack([(u - K160.cx) / K160.fx, (v - K160.cy) / K160.fy, np.ones_like(u, float)], -1)
    d_world = d_cam @ T[:3, :3].T  # t along (x, y, 1) is the z-depth
    rays = np.concatenate([np.broadcast_to(T[:3, 3], d_world.shape), d_world], -1).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    mesh_depth = np.where(np.isfinite(t_hit), t_hit, 0)
    both = (ours.depth > 0) & (mesh_depth > 0)
    assert both.sum() >= 0.95 * (mesh_depth > 0).sum()
    dd = np.abs(ours.depth - mesh_depth)[both]
    vs = fus.config.voxel_size
    assert np.median(dd) < 0.1 * vs
    assert np.mean(dd < vs) > 0.9  # the rest: silhouettes and thin parts, where mesh and TSDF differ
    # and against the true depth the frame was rendered with: no bias (the nearest-voxel march alone was
    # half a voxel short, as Open3D's ray_cast is)
    gt = both & (f.depth > 0)
    err = (ours.depth - f.depth)[gt]
    assert abs(float(np.median(err))) < 0.15 * vs
    assert float(np.median(np.abs(err))) < 0.5 * vs
    observed = f.color.astype(np.float32) / 255.0
    assert np.median(np.abs(ours.color - observed)[both]) < 0.06
    assert np.all(ours.weight[both] > 0)


def test_random_sizes_render_the_same_surface(fused: tuple[TSDFFusion, SyntheticDataset]) -> None:
    """The sequence that crashed or stalled Open3D's CPU ray_cast (random sizes, many calls): every size
    sees about the same share of surface, and a smaller image is the bigger one sampled."""
    fus, ds = fused
    rng = np.random.default_rng(0)
    coverage: dict[float, list[float]] = {}
    for _ in range(40):
        s = float(rng.choice([0.125, 0.25, 0.5, 1.0, 2.0]))
        f = ds[int(rng.integers(len(ds)))]
        assert f.T_world_cam is not None
        r = fus.raycast(_scaled(K160, s), f.T_world_cam)
        assert r.depth.shape == (int(120 * s), int(160 * s))
        coverage.setdefault(s, []).append(float((r.depth > 0).mean()))
    means = {s: float(np.mean(v)) for s, v in coverage.items()}
    assert min(means.values()) > 0.8, means
    assert max(means.values()) - min(means.values()) < 0.1, means


class _Gate:
    """An idle gate that reports the mapper busy for the first ``n`` checks."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.checks = 0
        self.waits = 0

    def busy(self) -> bool:
        self.checks += 1
        return self.checks <= self.n

    def wait_idle(self, timeout_s: float) -> None:
        self.waits += 1


def test_yielding_raycast_equals_the_plain_one_and_pauses_for_the_mapper(
    fused: tuple[TSDFFusion, SyntheticDataset],
) -> None:
    fus, ds = fused
    T = ds[3].T_world_cam
    assert T is not None
    plain = fus.raycast(K160, T)
    alone = fus.raycast(K160, T, yield_to_writer=True)  # the calling thread alone, in bands
    gate = _Gate(3)
    paused = fus.raycast(K160, T, idle=gate)
    for r in (alone, paused):
        np.testing.assert_array_equal(r.depth, plain.depth)
        np.testing.assert_array_equal(r.color, plain.color)
    assert gate.waits == 3 and (plain.depth > 0).mean() > 0.8


def test_a_waiting_integrate_goes_before_a_background_raycast() -> None:
    import threading

    ds = SyntheticDataset(intrinsics=K160, trajectory=OrbitTrajectory(frames=4, revolutions=4 / 240))
    fus = TSDFFusion(FusionConfig(voxel_size=0.04, weighting="uniform"))
    f0, f1 = ds[0], ds[1]
    assert f0.T_world_cam is not None and f1.T_world_cam is not None
    fus.integrate(f0.depth, f0.color, f0.intrinsics, f0.T_world_cam)
    fus._writer_pending = True  # as integrate() sets it while it waits for the lock
    out: list[object] = []
    reader = threading.Thread(
        target=lambda: out.append(fus.raycast(K160, f0.T_world_cam, yield_to_writer=True))
    )
    reader.start()
    reader.join(0.3)
    assert reader.is_alive() and fus.reader_yields == 1  # parked before its first band
    fus.integrate(f1.depth, f1.color, f1.intrinsics, f1.T_world_cam)  # fuses, lowers the flag, wakes it
    reader.join(10)
    assert not reader.is_alive() and out and fus.frames == 2
    after = fus.raycast(K160, f0.T_world_cam)  # it marched the map with the second frame fused
    np.testing.assert_array_equal(out[0].depth, after.depth)  # type: ignore[attr-defined]


def test_block_resolution_must_be_a_power_of_two() -> None:
    with pytest.raises(ValueError, match="power of two"):
        FusionConfig(block_resolution=12)
    assert FusionConfig(block_resolution=16).block_resolution == 16


def test_the_reference_is_pure_python_and_the_kernels_cacheable() -> None:
    """The slow reference runs the compiled kernel's own source with the Python helpers (no compiled call
    inside it); the compiled kernels are module-level functions (a closure is not found in numba's on-disk
    cache by the next process: it recompiled for ~6 s at every start)."""
    from mapper import _raycast as rc

    assert rc._march_rows_py.__code__ is rc._march_rows.py_func.__code__
    assert rc._march_rows_py.__globals__["_TRI"] is rc._trilinear_py
    assert rc._march_rows_py.__globals__["_VOXEL"] is rc._voxel_py
    assert rc._trilinear_py.__globals__["_VOXEL"] is rc._voxel_py
    for k in (rc._march_rows, rc._trilinear, rc._voxel):
        assert k.py_func.__closure__ is None and "<locals>" not in k.py_func.__qualname__


def test_a_snapshot_renders_the_map_as_it_was_while_the_map_fuses_on() -> None:
    """``TSDFFusion.snapshot()``: the same rendering as the live map at the copy (compiled noise-weighted
    fusion, whole rays and a depth prior), and still that rendering after more frames are fused, while the
    live map's changes; a copy of the active blocks only."""
    ds = SyntheticDataset(intrinsics=K160, trajectory=OrbitTrajectory(frames=24, revolutions=24 / 120))
    fus = TSDFFusion(FusionConfig(voxel_size=0.04, raycast_weight_threshold=0.01))
    for f in list(ds)[:8]:
        assert f.T_world_cam is not None
        fus.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    probe = ds[14]  # a view the first 8 frames saw only in part
    T = probe.T_world_cam
    assert T is not None
    prior = (probe.depth.astype(np.float32), 0.2)
    snap = fus.snapshot()
    assert snap.frames == 8 and snap.blocks == fus.active_blocks()
    r3 = fus.config.block_resolution**3
    assert snap.tsdf.shape == (snap.blocks * r3,) and snap.nbytes >= snap.blocks * r3 * 5 * 4
    then = [fus.raycast(K160, T), fus.raycast(K160, T, prior=prior)]
    for live, frozen in zip(then, [snap.raycast(K160, T), snap.raycast(K160, T, prior=prior)], strict=True):
        np.testing.assert_array_equal(frozen.depth, live.depth)
        np.testing.assert_array_equal(frozen.color, live.color)
        np.testing.assert_array_equal(frozen.weight, live.weight)
    for f in list(ds)[8:]:
        assert f.T_world_cam is not None
        fus.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
    now = fus.raycast(K160, T)
    assert fus.frames == 24 and (now.depth > 0).sum() > (then[0].depth > 0).sum()  # the live map changed
    assert not np.array_equal(now.color, then[0].color)
    later = snap.raycast(K160, T)
    np.testing.assert_array_equal(later.depth, then[0].depth)  # the snapshot did not
    np.testing.assert_array_equal(later.color, then[0].color)
    np.testing.assert_array_equal(snap.raycast(K160, T, prior=prior).color, then[1].color)
