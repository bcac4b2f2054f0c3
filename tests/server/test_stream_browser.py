"""The scene stream in the real operator client (Debian's chromium via Playwright, software WebGL): Spark
loads the server's ``.spz`` snapshot, 100 deltas are applied to its PackedSplats in place, and the client's
resident set equals the mapper's by checksum, also with 10% of the delta frames dropped on arrival (the
client sees the gaps and resyncs); an object highlighted through the tool lights its Gaussians."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from server_fixture import Live, make_app, serve
from splat_fixture import Mapper

from mapper._artifacts import mesh_ply
from server.client_static import client_installed
from server.streaming import StreamSettings

CHROMIUM = "/usr/bin/chromium"
OUT = Path(__file__).resolve().parents[2] / "out" / "client"
pytestmark = [
    pytest.mark.timeout(600),
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (make setup)"),
    pytest.mark.skipif(not client_installed(), reason="needs the client's npm packages (make setup)"),
]
sync_api = pytest.importorskip("playwright.sync_api")
GL_ARGS = [
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
CHAIR = 3  # an object of the served scene; the fixture mapper's first 50 Gaussians belong to it


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(poll_s=0.05, tick_s=0.5)
    v = ctx.store.latest_version()
    assert v is not None
    floor = np.array([[0, 0, 0], [8, 0, 0], [8, 6, 0], [0, 6, 0]], float)
    ctx.store.put_artifact(v, "mesh", mesh_ply(floor, np.array([[0, 1, 2], [0, 2, 3]])), "application/x-ply")
    yield from serve(app, ctx)


def _page(browser: Any, live: Live) -> Any:
    page = browser.new_context(viewport={"width": 1000, "height": 600}).new_page()
    page.errors = []  # type: ignore[attr-defined]
    page.on("pageerror", lambda e: page.errors.append(str(e)))  # type: ignore[attr-defined]
    page.add_init_script("sessionStorage.setItem('cogreal.session', 'stream-test')")
    page.goto(live.url + "/client/", timeout=120_000, wait_until="domcontentloaded")
    page.fill("#token", "dev-operator")
    page.click("#login button")
    return page


def _wait_version(page: Any, version: int, timeout_s: float = 120) -> None:
    page.wait_for_function(
        f"window.cogreal && window.cogreal.stream && window.cogreal.stream.version === {version}",
        timeout=timeout_s * 1000,
    )


def test_snapshot_and_100_deltas_with_drops_match_the_mapper(live: Live) -> None:
    mp = Mapper(live.ctx.store, n=600, objects=(CHAIR, 4))
    mp.publish()
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=GL_ARGS)
        try:
            page = _page(browser, live)
            _wait_version(page, mp.version)
            # Spark decoded the .spz itself: as many splats, each centre where our records put it
            spark = page.evaluate("window.cogreal.stream.sparkCheck()")
            assert spark["numSplats"] == spark["live"] == spark["resident"] == 600, spark
            assert spark["maxCenterError"] < 2e-3, spark
            assert page.evaluate("window.cogreal.stream.checksum()") == mp.checksum()
            page.wait_for_function("window.cogreal.state.meshVersion !== null", timeout=30_000)

            # 100 deltas, 10% of their frames lost on arrival. Each publish waits until the client holds
            # it (by the delta, or by the snapshot its resync brought): a client slower than the mapper
            # is given snapshots instead of deltas by design, so an unpaced loop on a slow machine could
            # apply no delta at all. A lost last frame is seen through the server's idle tick.
            page.evaluate("window.cogreal.stream.dropRate = 0.1")
            for _ in range(100):
                mp.evolve()
                mp.publish()
                _wait_version(page, mp.version, timeout_s=60)
            page.wait_for_function("window.cogreal.stream.stats.snapshots >= 2", timeout=30_000)
            stats = page.evaluate("window.cogreal.stream.stats")
            assert stats["dropped"] >= 3 and stats["gaps"] >= 1 and stats["resyncs"] >= 1, stats
            # every delta that was not lost is applied in place: a lost one costs one snapshot
            assert stats["deltas"] + stats["dropped"] >= 90 and stats["deltas"] >= 50, stats
            assert page.evaluate("window.cogreal.stream.checksum()") == mp.checksum(), stats
            spark = page.evaluate("window.cogreal.stream.sparkCheck()")
            assert spark["live"] == spark["resident"] == len(mp.ids) and spark["maxCenterError"] < 2e-3, spark

            # and without drops: every delta applied in place, no resync
            page.evaluate("window.cogreal.stream.dropRate = 0")
            before = page.evaluate("window.cogreal.stream.stats")
            for _ in range(10):
                mp.evolve()
                mp.publish()
            _wait_version(page, mp.version)
            after = page.evaluate("window.cogreal.stream.stats")
            assert after["snapshots"] == before["snapshots"] and after["deltas"] >= before["deltas"] + 1
            assert page.evaluate("window.cogreal.stream.checksum()") == mp.checksum()
            assert page.evaluate("window.cogreal.stream.lagMs") < 30_000

            # highlight the chair through the tool: its Gaussians light up in Spark
            r = httpx.post(
                live.url + "/v1/tools/highlight_objects",
                json={"mode": "set", "object_ids": [CHAIR]},
                headers={"Authorization": "Bearer dev-operator", "X-Session-Id": "stream-test"},
                timeout=30,
            )
            assert r.status_code == 200, r.text
            want = int((mp.inst == CHAIR).sum())
            assert want > 0
            page.wait_for_function(f"window.cogreal.stream.litCount() === {want}", timeout=30_000)
            OUT.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(OUT / "stream-highlight.png"))
            assert not page.errors, page.errors  # type: ignore[attr-defined]
        finally:
            browser.close()


def test_the_pages_mesh_blocks_equal_the_servers_mesh_after_updates(live: Live) -> None:
    from test_stream_mesh import BLOCK_M, _box, _mesh, _publish_mesh, _server_triangles

    from server.streaming._mesh_blocks import split_mesh
    from server.streaming._mesh_raster import parse_mesh_ply

    a = _box((2.25, 2.25, 0.25), 0.2, (0.8, 0.2, 0.2))
    b = _box((4.25, 2.25, 0.25), 0.2, (0.2, 0.8, 0.2))
    c = _box((3.25, 4.25, 0.75), 0.2, (0.2, 0.2, 0.8))
    b2 = (b[0] + [0.05, 0.0, 0.0], b[1], b[2])
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=GL_ARGS)
        try:
            page = _page(browser, live)
            page.wait_for_function(
                "window.cogreal.stream && window.cogreal.stream.meshVersion !== null", timeout=120_000
            )
            for boxes, base_is_full in (((a, b), None), ((a, b2, c), False), ((a, c), False)):
                v = _publish_mesh(live, ply := _mesh(*boxes))
                page.wait_for_function(f"window.cogreal.stream.meshVersion === {v}", timeout=60_000)
                got = [tuple(t) for t in page.evaluate("window.cogreal.stream.meshTriangles()")]
                assert got == _server_triangles(ply)
                blocks = split_mesh(parse_mesh_ply(ply), v, BLOCK_M).blocks
                assert page.evaluate("window.cogreal.stream.meshBlocks.size") == len(blocks)
                if base_is_full is False:  # it held the previous mesh: only the changed blocks came
                    assert page.evaluate("window.cogreal.stream.stats.meshBlocksBase") == v - 1
            assert page.evaluate("window.cogreal.state.meshVersion") == v
            assert not page.errors, page.errors  # type: ignore[attr-defined]
        finally:
            browser.close()
