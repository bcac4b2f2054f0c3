"""The TSDF mesh on the scene stream per TSDF block: a client holding the previous mesh gets only the
blocks that changed and the keys of those that went away, and what it holds equals the server's mesh."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from server_fixture import Live, make_app, serve
from splat_fixture import Mirror, soup
from test_streaming import _auth, _until, _ws
from websockets.sync.client import ClientConnection

from mapper._artifacts import MESH_TYPE, mesh_ply
from server.streaming import StreamSettings
from server.streaming._mesh_blocks import block_m_of, split_mesh
from server.streaming._mesh_raster import parse_mesh_ply

BLOCK_M = 0.5


def _box(
    centre: tuple[float, float, float], half: float, rgb: tuple[float, float, float]
) -> tuple[np.ndarray, ...]:
    c = np.asarray(centre)
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * half + c
    t = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # fmt: skip
    return v, t, np.tile(rgb, (8, 1))


def _mesh(*boxes: tuple[np.ndarray, ...]) -> bytes:
    vs, ts, cs, off = [], [], [], 0
    for v, t, c in boxes:
        vs.append(v)
        ts.append(t + off)
        cs.append(c)
        off += len(v)
    perm = np.random.default_rng(len(boxes)).permutation(sum(len(t) for t in ts))  # Open3D's order varies
    return mesh_ply(np.concatenate(vs), np.concatenate(ts)[perm], np.concatenate(cs), block_m=BLOCK_M)


def _server_triangles(ply: bytes) -> list[tuple[float, ...]]:
    m = parse_mesh_ply(ply)
    rgb = np.clip(np.round(m.colors * 255), 0, 255).astype(np.uint8)
    return sorted(soup(m.vertices, rgb, m.triangles))


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(poll_s=0.02, tick_s=0.3)
    yield from serve(app, ctx)


def _publish_mesh(live: Live, ply: bytes) -> int:
    store = live.ctx.store
    latest = store.latest()
    v = store.publish(latest.model_copy(update={"version": latest.version + 1}))
    store.put_artifact(v, "mesh", ply, MESH_TYPE)
    return v


def _until_mesh(ws: ClientConnection, m: Mirror, version: int) -> None:
    _until(ws, m, version, 15.0, attr="mesh_version")


def test_mesh_updates_are_the_changed_blocks_and_the_client_equals_the_server(live: Live) -> None:
    a = _box((0.25, 0.25, 0.25), 0.1, (0.8, 0.2, 0.2))  # block (0, 0, 0)
    b = _box((1.25, 0.25, 0.25), 0.1, (0.2, 0.8, 0.2))  # block (2, 0, 0)
    c = _box((-0.75, 1.25, 0.25), 0.1, (0.2, 0.2, 0.8))  # block (-2, 2, 0)
    b2 = (b[0] + [0.05, 0.0, 0.0], b[1], b[2])  # moved within its block
    v1 = _publish_mesh(live, first := _mesh(a, b))
    assert block_m_of(first) == BLOCK_M
    with _ws(live) as ws:
        _auth(ws)
        m = Mirror()
        _until_mesh(ws, m, v1)
        assert m.triangles() == _server_triangles(first) and len(m.blocks) == 2
        v2 = _publish_mesh(live, second := _mesh(a, b2, c))
        _until_mesh(ws, m, v2)
        assert m.triangles() == _server_triangles(second) and len(m.blocks) == 3
        whole = split_mesh(parse_mesh_ply(second), v2, BLOCK_M)
        block_a = len(whole.blocks[(0, 0, 0)])
        assert m.mesh_bytes[-1] == m.mesh_bytes[0] - block_a + len(whole.blocks[(-2, 2, 0)])  # a not resent
        v3 = _publish_mesh(live, third := _mesh(a, c))  # b's block went away
        _until_mesh(ws, m, v3)
        assert m.triangles() == _server_triangles(third) and sorted(m.blocks) == [(-2, 2, 0), (0, 0, 0)]
    with _ws(live) as late:  # a client that joins now gets the whole mesh
        _auth(late)
        m2 = Mirror()
        _until_mesh(late, m2, v3)
        assert m2.triangles() == _server_triangles(third)


def test_a_block_is_the_same_bytes_whatever_order_the_mesh_lists_it_in() -> None:
    a = _box((0.25, 0.25, 0.25), 0.1, (0.8, 0.2, 0.2))
    one = split_mesh(parse_mesh_ply(_mesh(a)), 1, BLOCK_M)
    v, t, col = a
    perm = np.random.default_rng(7).permutation(8)
    inv = np.argsort(perm)
    rolled = np.roll(inv[t], 1, axis=1)[::-1]  # vertices renumbered, triangles reordered and rotated
    other = split_mesh(parse_mesh_ply(mesh_ply(v[perm], rolled, col[perm], block_m=BLOCK_M)), 1, BLOCK_M)
    assert one.blocks == other.blocks
