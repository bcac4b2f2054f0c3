"""The remote-stereo host render beyond the Gaussians: the TSDF mesh under them (against a slow reference),
the session's overlays (highlighted objects' Gaussians, routes, the robot) and the quality colours."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "tools"))

from scene_fixture import FAST, publish

from mapper._artifacts import mesh_ply
from mapper.gaussians import GaussianModel, SplatPublisher, arrays_of
from scene_model import SceneStoreAPI, open_store
from server._errors import BadRequestError
from server.streaming._mesh_raster import (
    MeshArrays,
    cluster_mesh,
    parse_mesh_ply,
    rasterize_mesh,
    rasterize_mesh_reference,
)
from server.streaming._overlays import (
    Overlays,
    Place,
    Route,
    draw,
    gather,
    new_trail,
    quality_rgb,
    tint,
)
from server.streaming._stereo import EyePose, StereoRenderer
from tools import ToolContext

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def _look(eye: tuple[float, float, float], at: tuple[float, float, float]) -> np.ndarray:
    """camera -> map (OpenCV axes) looking from ``eye`` at ``at``, z up in the map."""
    f = np.subtract(at, eye) / np.linalg.norm(np.subtract(at, eye))
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, d, f, eye
    return T


def _box_mesh() -> bytes:
    """Two coloured quads: a red wall at x = 3 and a green one at x = 5 half hidden behind it."""
    v = np.array(
        [[3, -1, 0], [3, 1, 0], [3, 1, 2], [3, -1, 2], [5, -2, -1], [5, 3, -1], [5, 3, 3], [5, -2, 3]], float
    )
    c = np.array([[1, 0, 0]] * 4 + [[0, 1, 0]] * 4, float)
    t = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    return mesh_ply(v, t, c)


def test_mesh_raster_matches_reference_and_keeps_the_nearest() -> None:
    mesh = parse_mesh_ply(_box_mesh())
    T = np.linalg.inv(_look((0.0, 0.5, 1.0), (4.0, 0.5, 1.0)))
    K = np.array([12.0, 12.0, 11.5, 9.5])
    bg = np.full((20, 24, 3), 0.1, np.float32)
    fast, zf = rasterize_mesh(mesh, T, K, 24, 20, bg)
    slow, zs = rasterize_mesh_reference(mesh, T, K, 24, 20, bg)
    np.testing.assert_allclose(fast, slow, atol=1e-5)
    np.testing.assert_allclose(np.where(np.isinf(zf), -1, zf), np.where(np.isinf(zs), -1, zs), atol=1e-9)
    centre, side, corner = fast[10, 12], fast[10, 7], fast[1, 1]
    assert centre[0] > 0.9 and centre[1] < 0.1  # the near red wall wins at the centre
    assert side[1] > 0.9 and side[0] < 0.1  # the far green wall shows beside it (y = 2)
    assert np.allclose(corner, 0.1)  # nothing there: the background
    assert abs(zf[10, 12] - 3.0) < 1e-6


def test_mesh_raster_in_slices_gives_the_same_image_and_calls_between_per_slice() -> None:
    mesh = parse_mesh_ply(_box_mesh())  # 8 vertices, 4 triangles
    T = np.linalg.inv(_look((0.0, 0.5, 1.0), (4.0, 0.5, 1.0)))
    K = np.array([12.0, 12.0, 11.5, 9.5])
    bg = np.full((20, 24, 3), 0.1, np.float32)
    whole, zw = rasterize_mesh(mesh, T, K, 24, 20, bg)
    calls: list[int] = []
    for chunk, calls_expected in ((1, 8 + 4), (3, 3 + 2), (100, 1 + 1)):
        calls.clear()
        part, zp = rasterize_mesh(mesh, T, K, 24, 20, bg, between=lambda: calls.append(1), chunk=chunk)
        assert np.array_equal(whole, part) and np.array_equal(zw, zp)
        assert len(calls) == calls_expected
    with pytest.raises(BadRequestError, match="chunk"):
        rasterize_mesh(mesh, T, K, 24, 20, bg, chunk=0)


def _fine_wall(step: float) -> MeshArrays:
    """A 2 x 2 m wall at x = 3 triangulated on a ``step`` grid, its colour a smooth gradient over y and z."""
    n = round(2.0 / step) + 1
    ys, zs = np.meshgrid(np.linspace(-1, 1, n), np.linspace(0, 2, n))
    v = np.stack([np.full(ys.size, 3.0), ys.ravel(), zs.ravel()], 1)
    c = np.stack([(ys.ravel() + 1) / 2, zs.ravel() / 2, np.full(ys.size, 0.3)], 1)
    i = np.arange(n * n).reshape(n, n)
    a, b, d, e = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    t = np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, d], 1)])
    return parse_mesh_ply(mesh_ply(v, t, c))


def test_mesh_clustering_draws_fewer_triangles_for_nearly_the_same_image() -> None:
    """``cluster_mesh`` (the eyes' level of detail, ``StereoSettings.mesh_cell_m``): a cell finer than the
    mesh's spacing keeps every triangle and vertex; a coarser one keeps a fraction of the triangles, none
    collapsed or repeated, and the wall drawn from them covers the same pixels (but its rim) in nearly the
    same colours."""
    fine = _fine_wall(0.01)  # 201 x 201 vertices, 80,000 triangles
    same = cluster_mesh(fine, 0.004)
    assert len(same.triangles) == len(fine.triangles) and len(same.vertices) == len(fine.vertices)
    coarse = cluster_mesh(fine, 0.04)
    tri = coarse.triangles
    assert len(tri) < len(fine.triangles) / 10
    assert np.all((tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2]))
    assert len(np.unique(np.sort(tri, 1), axis=0)) == len(tri)
    T = np.linalg.inv(_look((1.5, 0.0, 1.0), (3.0, 0.0, 1.0)))  # the wall: 80 px across
    K = np.array([60.0, 60.0, 63.5, 63.5])
    bg = np.zeros((128, 128, 3), np.float32)
    full, zf = rasterize_mesh(fine, T, K, 128, 128, bg)
    lod, zl = rasterize_mesh(coarse, T, K, 128, 128, bg)
    hit_f, hit_l = np.isfinite(zf), np.isfinite(zl)
    assert hit_f.sum() > 4000 and (hit_f ^ hit_l).sum() < 0.05 * hit_f.sum()  # the rim: a cell's mean
    both = hit_f & hit_l
    assert np.abs(full[both] - lod[both]).max() < 0.01  # a linear gradient: the cells' means are on it
    assert np.abs(zf[both] - zl[both]).max() < 0.005
    with pytest.raises(BadRequestError, match="cell"):
        cluster_mesh(fine, 0.0)
    with pytest.raises(BadRequestError, match="cell"):
        cluster_mesh(fine, float("nan"))


def test_mesh_parse_refuses_what_it_cannot_read() -> None:
    good = _box_mesh()
    for bad, why in [(b"not a ply", "not a PLY"), (good[:-3], "size"), (good.replace(b"binary_little_endian", b"ascii"), "binary")]:  # fmt: skip
        with pytest.raises(BadRequestError, match=why):
            parse_mesh_ply(bad)
    broken = bytearray(good)
    broken[-4:] = (99).to_bytes(4, "little")  # a face pointing past the vertices
    with pytest.raises(BadRequestError, match="face"):
        parse_mesh_ply(bytes(broken))


def test_tint_lights_only_the_highlighted_and_rated_objects() -> None:
    rgb = np.full((6, 3), 0.5, np.float32)
    ids = np.array([-1, 3, 3, 4, 7, 7])
    out = tint(rgb, ids, Overlays(highlights=frozenset({3})))
    assert (out[[0, 3, 4, 5]] == 0.5).all() and (out[1:3, 0] > 0.7).all() and (out[1:3, 2] < 0.4).all()
    assert tint(rgb, None, Overlays(highlights=frozenset({3}))) is rgb  # no object ids: unchanged
    q = tint(rgb, ids, Overlays(quality={7: quality_rgb(30.0, 1.0), 4: quality_rgb(15.0, 1.0)}))
    assert q[4, 1] > q[4, 0] and q[3, 0] > q[3, 1] and (q[[0, 1, 2]] == 0.5).all()  # green good, red bad


def test_draw_puts_the_route_and_robot_where_they_project() -> None:
    img = np.zeros((64, 64, 3), np.uint8)
    T = np.linalg.inv(_look((0.0, 0.0, 2.0), (3.0, 0.0, 0.0)))
    K = np.array([40.0, 40.0, 31.5, 31.5])
    ov = Overlays(
        routes=[Route(points=[(2.0, -1.0), (2.0, 1.0)], color=(255, 204, 51))], robot=(4.0, 0.0, 0.0)
    )
    draw(img, T, K, ov)
    yellow = (img[..., 0] > 200) & (img[..., 1] > 150) & (img[..., 2] < 120)
    assert yellow.sum() > 20
    ys, xs = np.nonzero(yellow)
    pc = T[:3, :3] @ np.array([2.0, 0.0, 0.05]) + T[:3, 3]  # the route's midpoint projects near here
    u, v = K[0] * pc[0] / pc[2] + K[2], K[1] * pc[1] / pc[2] + K[3]
    assert np.min(np.hypot(xs - u, ys - v)) < 3
    blue = (img[..., 2] > 200) & (img[..., 0] < 100)
    assert blue.sum() > 10  # the robot's outline
    behind = np.zeros_like(img)
    draw(behind, np.linalg.inv(_look((0.0, 0.0, 2.0), (-3.0, 0.0, 0.0))), K, ov)
    assert behind.sum() == 0  # behind the eye: nothing drawn


def _yellow(img: np.ndarray) -> np.ndarray:
    return (img[..., 0] > 150) & (img[..., 1] > 110) & (img[..., 2] < 120) & (img[..., 0] > img[..., 2] + 60)


def _wall_view() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An eye at (0, 0, 1.8) looking along +x down at ``_box_mesh``'s red wall: (T_cam_world, K, the mesh's
    colour image as uint8, its depth), 64x64."""
    mesh = parse_mesh_ply(_box_mesh())
    T = np.linalg.inv(_look((0.0, 0.0, 1.8), (4.0, 0.0, 0.4)))
    K = np.array([40.0, 40.0, 31.5, 31.5])
    colour, depth = rasterize_mesh(mesh, T, K, 64, 64, np.zeros((64, 64, 3), np.float32))
    return T, K, (colour * 255 + 0.5).astype(np.uint8), depth


def test_routes_and_places_behind_the_mesh_are_hidden() -> None:
    T, K, base, depth = _wall_view()
    red = (base[..., 0] > 200) & (base[..., 1] < 50)
    inner = red.copy()  # the wall less 3 px at its border (line width, anti-aliasing)
    for ax in (0, 1):
        for d in (-3, 3):
            inner &= np.roll(red, d, axis=ax)
    behind = Overlays(routes=[Route(points=[(4.0, -2.0), (4.0, 2.0)], color=(255, 204, 51))])
    seen = _yellow(draw(base.copy(), T, K, behind, depth))
    unsorted = _yellow(draw(base.copy(), T, K, behind))  # no depth test: over the wall
    assert (unsorted & inner).sum() > 10 and (seen & inner).sum() == 0
    assert (seen & ~red).sum() > 10  # where the wall does not cover it, the route shows
    far_wall = np.full_like(depth, 50.0)  # a surface behind everything: the same image as no depth test
    assert np.array_equal(draw(base.copy(), T, K, behind, far_wall), draw(base.copy(), T, K, behind))
    assert not _yellow(draw(base.copy(), T, K, behind, np.full_like(depth, 1.0))).any()  # all in front

    # a named place: ring and label where it shows, nothing of it behind the wall
    def place_px(img: np.ndarray) -> np.ndarray:  # PLACE's light cyan, anti-aliased over black
        c = img.astype(int)
        return (c[..., 2] > 110) & (c[..., 1] > 90) & (c[..., 0] < c[..., 1])

    near = draw(base.copy(), T, K, Overlays(places=[Place(name="dock", point=(2.0, 0.0, 0.0))]), depth)
    far = draw(base.copy(), T, K, Overlays(places=[Place(name="dock", point=(4.0, 0.0, 0.0))]), depth)
    far_unsorted = draw(base.copy(), T, K, Overlays(places=[Place(name="dock", point=(4.0, 0.0, 0.0))]))
    assert place_px(near).sum() > 30 and place_px(far_unsorted).sum() > 30 and not place_px(far).any()
    pc = T[:3, :3] @ np.array([2.0, 0.0, 0.3]) + T[:3, 3]  # the label stands on its anchor 0.3 m up
    v = K[1] * pc[1] / pc[2] + K[3]
    rows = np.nonzero(place_px(near))[0]
    assert ((rows > v - 8) & (rows <= v + 1)).sum() > 10  # the text's glyphs, just above the anchor


def test_a_segment_crossing_the_eye_plane_is_clipped_not_dropped() -> None:
    img = np.zeros((64, 64, 3), np.uint8)
    T = np.linalg.inv(_look((0.0, 0.0, 2.0), (3.0, 0.0, 0.0)))
    K = np.array([40.0, 40.0, 31.5, 31.5])
    draw(img, T, K, Overlays(routes=[Route(points=[(-2.0, 0.0), (3.0, 0.0)], color=(255, 204, 51))]))
    ys, xs = np.nonzero(_yellow(img))
    assert len(ys) > 20 and ys.max() == 63  # from the goal's end down to the image's bottom edge
    pc = T[:3, :3] @ np.array([3.0, 0.0, 0.05]) + T[:3, 3]
    assert np.min(np.hypot(xs - (K[0] * pc[0] / pc[2] + K[2]), ys - (K[1] * pc[1] / pc[2] + K[3]))) < 3


def test_gather_reads_the_session_and_the_robot() -> None:
    with tempfile.TemporaryDirectory() as d:
        store = open_store(f"sqlite:///{Path(d) / 'g.db'}")
        publish(store, 1)
        ctx = ToolContext(store, FAST)
        ctx.session("op").highlights = [3, 5]
        trail = new_trail()
        ov = gather(ctx, "op", trail, quality=True)
        assert ov.highlights == {3, 5} and ov.robot is not None and len(trail) == 1
        assert set(ov.quality) >= {1, 3, 8} and ov.quality[8][0] > ov.quality[8][1]  # lamp: 15 dB, red
        assert gather(ctx, None, trail, quality=False).highlights == frozenset()
        assert ov.places == []
        from scene_model import MemoryKind, MemoryRecordIn

        store.remember(
            MemoryRecordIn(
                kind=MemoryKind.PLACE, text="dock", name="dock", point=(1.0, 2.0, 0.0), scene_version=1
            )
        )
        store.remember(
            MemoryRecordIn(kind=MemoryKind.POINT, text="dusty", point=(0.0, 0.0, 0.0), scene_version=1)
        )
        ctx2 = ToolContext(store, FAST)  # a fresh memory cache
        assert gather(ctx2, None, new_trail(), quality=False).places == [
            Place(name="dock", point=(1.0, 2.0, 0.0))
        ]
        store.close()


def _splat_model() -> GaussianModel:
    """A grid of Gaussians on the plane x = 4 (y -1..1, z 0..2); the left half belongs to object 3."""
    ys, zs = np.meshgrid(np.linspace(-1, 1, 30), np.linspace(0, 2, 30))
    n = ys.size
    means = np.c_[np.full(n, 4.0), ys.ravel(), zs.ravel()]
    m = GaussianModel()
    inst = torch.from_numpy(np.where(ys.ravel() < 0, 3, -1))
    m.append(torch.tensor(means), torch.full((n,), 0.05), torch.full((n, 3), 0.4), 0.95, instance=inst)
    return m


def _host_store(tmp_path: Path) -> SceneStoreAPI:
    """The hand-made room's Scene Model with the host's artefacts: the Gaussians of ``_splat_model`` with
    their object ids (the ``splats`` snapshot) and ``_box_mesh``'s walls."""
    store = open_store(f"sqlite:///{tmp_path / 'host.db'}")
    publish(store, 1)
    v = store.latest_version()
    assert v is not None
    m = _splat_model()
    m.save_ply(tmp_path / "g.ply")
    store.put_artifact(v, "gaussians", (tmp_path / "g.ply").read_bytes(), "application/x-ply")
    snap = SplatPublisher().publish(v, arrays_of(m), m.ids.numpy(), m.instance.numpy()).snapshot
    store.put_artifact(v, "splats", snap, "application/octet-stream")
    store.put_artifact(v, "mesh", _box_mesh(), "application/x-ply")  # the red wall is in front at x = 3
    return store


def test_renderer_draws_mesh_gaussians_and_highlights(tmp_path: Path) -> None:
    store = _host_store(tmp_path)
    r = StereoRenderer(store, "default", 192, 128)
    eye = EyePose(
        matrix=(_look((0.0, 0.0, 1.0), (4.0, 0.0, 1.0)) @ GL_TO_CV).T.reshape(-1).tolist(), fov_y_deg=90
    )
    from io import BytesIO

    from PIL import Image

    def img(ov: Overlays | None) -> np.ndarray:
        return np.asarray(Image.open(BytesIO(r.render(eye, ov)[0])).convert("RGB")).astype(float)

    plain = img(None)
    # f = 64 px: the Gaussians' square (depth 4) spans columns 80-111 and rows 48-79, over the red wall
    # (depth 3, columns 74-117) over the green one (depth 5, y = 2 at column 70)
    assert plain[63, 76, 0] > 150 and plain[63, 76, 1] < 80  # red mesh beside the Gaussians
    assert plain[63, 70, 1] > 150 and plain[63, 70, 0] < 80  # green mesh beyond it
    assert abs(plain[63, 95] - 0.4 * 255).max() < 25  # the grey Gaussians in front
    lit = img(Overlays(highlights=frozenset({3})))
    left, right = np.s_[56:72, 82:93], np.s_[56:72, 98:109]  # object 3 is y < 0: the image's right side
    assert np.abs(lit[right] - plain[right]).mean() > 10
    assert np.abs(lit[left] - plain[left]).mean() < 3
    store.close()


def test_renderer_draws_the_mesh_at_its_level_of_detail(tmp_path: Path) -> None:
    """``mesh_cell_m``: the renderer clusters the mesh artefact once (the fine wall: a tenth of its
    triangles at 4 cm) and draws it; without it, every triangle."""
    store = open_store(f"sqlite:///{tmp_path / 'lod.db'}")
    publish(store, 1)
    v = store.latest_version()
    assert v is not None
    fine = _fine_wall(0.01)
    store.put_artifact(v, "mesh", mesh_ply(fine.vertices, fine.triangles, fine.colors), "application/x-ply")
    eye = EyePose(
        matrix=(_look((0.0, 0.0, 1.0), (3.0, 0.0, 1.0)) @ GL_TO_CV).T.reshape(-1).tolist(), fov_y_deg=90
    )
    from io import BytesIO

    from PIL import Image

    images = {}
    for cell in (None, 0.04):
        r = StereoRenderer(store, "default", 96, 96, mesh_cell_m=cell)
        images[cell] = np.asarray(Image.open(BytesIO(r.render(eye)[0])).convert("RGB")).astype(float)
        assert r._mesh is not None
        n = len(r._mesh.triangles)
        assert n == len(fine.triangles) if cell is None else n < len(fine.triangles) / 10
        r.close()
    assert np.abs(images[None] - images[0.04])[10:-10, 10:-10].mean() < 3
    store.close()


def _yawed(eye: tuple[float, float, float], yaw_deg: float, pitch_deg: float = 0.0) -> list[float]:
    a, p = np.radians(yaw_deg), np.radians(pitch_deg)
    at = np.add(eye, [np.cos(a) * np.cos(p), np.sin(a) * np.cos(p), np.sin(p)])
    return (_look(eye, tuple(at)) @ GL_TO_CV).T.reshape(-1).tolist()


def test_reprojection_brings_a_late_frame_to_the_current_view(tmp_path: Path) -> None:
    from server.streaming._reproject import reproject, warp_affine

    m = _yawed((0.0, 0.0, 1.0), 0.0)
    np.testing.assert_allclose(warp_affine(m, m, 100.0, 64, 48), [[1, 0, 0], [0, 1, 0]], atol=1e-12)
    A = warp_affine(m, _yawed((0.0, 0.0, 1.0), 2.0), 100.0, 64, 48)
    # turning left (yaw +2 deg about the map's z): the old frame's content moves right by f tan(2 deg)
    assert abs(A[0, 2] - 100 * np.tan(np.radians(2))) < 0.2 and abs(A[1, 2]) < 0.2
    store = _host_store(tmp_path)
    r = StereoRenderer(store, "default", 160, 120)
    from io import BytesIO

    from PIL import Image

    def render(matrix: list[float]) -> np.ndarray:
        jpeg = r.render(EyePose(matrix=matrix, fov_y_deg=70))[0]
        return np.asarray(Image.open(BytesIO(jpeg)).convert("RGB")).astype(np.float32)

    then = _yawed((0.0, 0.2, 1.0), 0.0)
    for yaw, pitch in [(3.0, 0.0), (-2.0, 1.5)]:
        now = _yawed((0.0, 0.2, 1.0), yaw, pitch)
        old, truth = render(then), render(now)
        warped = reproject(old.astype(np.uint8), then, now, 70).astype(np.float32)
        inner = np.s_[15:-15, 20:-20]  # what the old frame covers
        stale_err = np.abs(old - truth)[inner].mean()
        warped_err = np.abs(warped - truth)[inner].mean()
        assert warped_err < 0.5 * stale_err, (yaw, pitch, stale_err, warped_err)
    store.close()


def test_no_overlays_before_the_first_version_and_a_lower_priority_render_thread(tmp_path: Path) -> None:
    import os
    import threading

    store = open_store(f"sqlite:///{tmp_path / 'empty.db'}")
    try:
        ctx = ToolContext(store, FAST)
        assert gather(ctx, None, new_trail(), quality=True) == Overlays()  # an RSIS session waits, not dies
        r = StereoRenderer(store, "default", 64, 64, render_nice=5)
        mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        got = r.executor.submit(lambda: os.getpriority(os.PRIO_PROCESS, threading.get_native_id())).result()
        assert got == min(19, mine + 5)  # the eyes yield the cores to the mapper's ingest
        r.close()
    finally:
        store.close()


def test_the_eyes_wait_while_the_mapper_is_inside_a_frame(tmp_path: Path) -> None:
    import threading
    import time

    from mapper import IngestBeacon
    from server.streaming import StereoSettings
    from server.streaming._stereo import BeaconLink, beacon_link

    store = _host_store(tmp_path)
    w = IngestBeacon.create(tmp_path / "beacon")
    eye = EyePose(
        matrix=(_look((0.0, 0.0, 1.0), (4.0, 0.0, 1.0)) @ GL_TO_CV).T.reshape(-1).tolist(), fov_y_deg=90
    )
    settings = StereoSettings(ingest_beacon=str(tmp_path / "beacon"), beacon_max_wait_s=2.0)
    r = StereoRenderer(store, "default", 96, 64, beacon=beacon_link(settings))
    free, _ = r.render(eye)  # the beacon dark: no wait
    assert r.yielded_s == 0.0
    lit, done = threading.Event(), threading.Event()

    def frame() -> None:
        with w.frame():
            lit.set()
            time.sleep(0.5)
        done.set()

    t = threading.Thread(target=frame)
    t.start()
    lit.wait(5)
    t0 = time.monotonic()
    jpeg, ms = r.render(eye)
    took = time.monotonic() - t0
    t.join()
    assert done.is_set() and took > 0.3  # it rendered after the mapper's frame, not beside it
    assert r.yielded_s > 0.3 and ms < 1000 * took - 300  # the render time is the work, not the wait
    assert jpeg == free  # the same image
    r.close()
    w.close()
    assert beacon_link(StereoSettings()) is None
    # the mapper removed its beacon (or has not made it yet): no waits; tried again once a second
    link = BeaconLink(str(tmp_path / "beacon"), 0.5)
    assert link.get() is None and link.wait_dark() == 0.0 and not link.lit()
    w2 = IngestBeacon.create(tmp_path / "beacon")
    with w2.frame():
        assert not link.lit()  # not tried again yet
        time.sleep(1.05)
        assert link.lit()  # the new beacon, opened on the next try
    assert not link.lit()
    link.close()
    w2.close()
    store.close()
