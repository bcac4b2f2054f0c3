"""Remote stereo over WebRTC: the refusals of ``POST /v1/webrtc/offer`` (no token, viewer and agent roles,
a bad Origin, a malformed offer), and in Debian's chromium the operator client's remote-stereo mode:
it connects with ``iceServers: []``, receives non-blank frames for both eyes rendered by the host from its
head pose, and the frames change when the view turns."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import torch
from server_fixture import Live, make_app, serve

from mapper.gaussians import GaussianModel
from server.client_static import client_installed
from server.streaming import StereoSettings

CHROMIUM = "/usr/bin/chromium"
OUT = Path(__file__).resolve().parents[2] / "out" / "client"
GL_ARGS = [
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
RTC_ARGS = ["--allow-loopback-in-peer-connection", "--disable-features=WebRtcHideLocalIpsWithMdns"]


def _gaussians_ply() -> bytes:
    """A ring of Gaussians around the room's centre, red on one side and blue on the other."""
    n = 3000
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.tile(np.linspace(0.1, 2.0, 10), n // 10)
    means = np.c_[4 + 2.5 * np.cos(a), 3 + 2.5 * np.sin(a), z]
    rgb = np.c_[(np.cos(a) > 0) * 0.9 + 0.05, np.full(n, 0.3), (np.cos(a) <= 0) * 0.9 + 0.05]
    m = GaussianModel()
    m.append(torch.tensor(means), torch.full((n,), 0.08), torch.tensor(rgb), 0.9)
    with tempfile.TemporaryDirectory() as d:
        m.save_ply(Path(d) / "g.ply")
        return (Path(d) / "g.ply").read_bytes()


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stereo_settings = StereoSettings(eye_width=128, eye_height=128)
    v = ctx.store.latest_version()
    assert v is not None
    ctx.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
    yield from serve(app, ctx, loop="asyncio")


def _offer(live: Live, token: str | None, body: Any, **headers: str) -> httpx.Response:
    h = dict(headers)
    if token:
        h["Authorization"] = f"Bearer {token}"
    return httpx.post(live.url + "/v1/webrtc/offer", json=body, headers=h, timeout=30)


def test_offer_refusals(live: Live) -> None:
    offer = {"sdp": "v=0\r\nm=application 9 UDP/DTLS/SCTP webrtc-datachannel\r\n", "type": "offer"}
    r = _offer(live, None, offer)
    assert r.status_code == 401 and r.json()["error"] == "unauthenticated"
    for token in ("dev-viewer", "dev-agent"):
        r = _offer(live, token, offer)
        assert r.status_code == 403 and "remote-stereo" in r.json()["message"], r.text
    r = _offer(live, "dev-operator", offer, Origin="http://evil.example")
    assert r.status_code == 403 and r.json()["error"] == "forbidden_origin"
    r = _offer(live, "dev-operator", {"sdp": "v=0", "type": "answer"})
    assert r.status_code == 422 and "type" in r.text
    r = _offer(live, "dev-operator", {"sdp": "x" * 100_001, "type": "offer"})  # the app's body limit
    assert r.status_code == 413 and r.json()["error"] == "payload_too_large"
    r = _offer(live, "dev-operator", {"sdp": "not an sdp", "type": "offer"})
    assert r.status_code == 422 and "data-channel" in r.text, r.text
    assert not getattr(live.app.state, "stereo_sessions", set())  # nothing left open


def test_pose_messages_are_bounded() -> None:
    from pydantic import ValidationError

    from server.streaming._stereo import PoseMessage

    eye = {"matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 4, 3, 1.5, 1], "fov_y_deg": 60}
    ok = PoseMessage.model_validate({"type": "pose", "id": 1, "t": 5.0, "eyes": [eye, eye]})
    assert ok.eyes[0].T_world_cam()[:3, 3].tolist() == [4, 3, 1.5]
    bad = [
        {**eye, "matrix": [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]},  # not a rotation
        {**eye, "matrix": [float("nan")] * 16},
        {**eye, "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1e9, 0, 0, 1]},  # beyond +-10 km
        {**eye, "fov_y_deg": 179},
        {**eye, "matrix": [1.0] * 15},
    ]
    for e in bad:
        with pytest.raises(ValidationError):
            PoseMessage.model_validate({"type": "pose", "id": 1, "t": 5.0, "eyes": [e, eye]})
    with pytest.raises(ValidationError):
        PoseMessage.model_validate({"type": "pose", "id": 1, "t": 5.0, "eyes": [eye]})


@contextmanager
def _operator_page(live: Live) -> Iterator[tuple[Any, list[str]]]:
    """The operator client in Debian's chromium (software GL, loopback WebRTC), logged in as operator with
    the map loaded; yields the page and the page errors seen so far (a list that keeps growing)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[*GL_ARGS, *RTC_ARGS])
        try:
            page = browser.new_context(viewport={"width": 1000, "height": 600}).new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(live.url + "/client/?nostream", timeout=120_000, wait_until="domcontentloaded")
            page.fill("#token", "dev-operator")
            page.click("#login button")
            page.wait_for_function("window.cogreal.state.loadedAt !== null", timeout=120_000)
            yield page, errors
        finally:
            browser.close()


def _eye(page: Any, eye: str) -> np.ndarray:
    data = page.evaluate(
        f"Array.from(document.getElementById('{eye}').getContext('2d').getImageData(0, 0, 128, 128).data)"
    )
    return np.array(data, np.float32).reshape(128, 128, 4)[..., :3]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (make setup)")
@pytest.mark.skipif(not client_installed(), reason="needs the client's npm packages (make setup)")
def test_remote_stereo_in_the_client(live: Live) -> None:
    with _operator_page(live) as (page, errors):
        page.check("#remote-stereo")
        page.wait_for_function(
            "window.cogreal.stereo && window.cogreal.stereo.frames[0] >= 1 && window.cogreal.stereo.frames[1] >= 1",
            timeout=120_000,
        )
        left, right = _eye(page, "eye-left"), _eye(page, "eye-right")
        assert left.std() > 8 and right.std() > 8, (left.std(), right.std())  # not blank
        assert np.abs(left - right).mean() > 0.5  # two eyes, two viewpoints
        OUT.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(OUT / "remote-stereo.png"))
        # turn the view (an orbit drag): new frames from the new pose differ
        seen = page.evaluate("window.cogreal.stereo.poseId")
        page.mouse.move(300, 300)
        page.mouse.down()
        page.mouse.move(520, 300, steps=8)
        page.mouse.up()
        page.wait_for_function(
            f"window.cogreal.stereo.lastPose[0] > {seen} && window.cogreal.stereo.lastPose[1] > {seen}",
            timeout=120_000,
        )
        page.wait_for_timeout(500)
        turned = _eye(page, "eye-left")
        assert np.abs(turned - left).mean() > 3, np.abs(turned - left).mean()
        st = page.evaluate("window.cogreal.stereo")
        assert st["latencies"] and all(0 < x < 60_000 for x in st["latencies"]), st["latencies"]
        assert st["reprojected"] > 0  # late frames during the drag were warped to the head pose
        # the page's reprojection is the same math as server.streaming._reproject
        from server.streaming._reproject import warp_affine

        a = [1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 4, 3, 1.5, 1]
        c, s_ = np.cos(0.05), np.sin(0.05)
        b = [c, s_, 0, 0, -s_, c, 0, 0, 0, 0, 1, 0, 4, 3, 1.5, 1]  # rolled 0.05 rad
        for m0, m1 in ((a, b), (b, a)):
            js = page.evaluate(
                "([m0, m1]) => import('/client/stereo.js').then((m) => m.warpAffine(m0, m1, 100, 64, 48))",
                [m0, m1],
            )
            A = warp_affine(m0, m1, 100.0, 64, 48)
            np.testing.assert_allclose(js, [A[0, 0], A[1, 0], A[0, 1], A[1, 1], A[0, 2], A[1, 2]], atol=1e-9)
        assert st["errors"] == [] and not errors, (st["errors"], errors)


@pytest.mark.parametrize("render_in", ["process", "thread"])
def test_python_client_gets_both_eyes_and_shutdown_closes_sessions(tmp_path: Path, render_in: str) -> None:
    """The aiortc client of ``server.streaming.stereo_client`` against a real server, with the sessions in
    the render process (the default) and in the server (the fallback): decoded frames for both eyes that
    follow the head pose; the app's shutdown closes the session it still holds (render loop, timers, peer
    connection; the render process) instead of leaving pending tasks."""
    import asyncio
    import threading
    import time

    from live_http import serve_in_thread

    from server.streaming.stereo_client import StereoClient, orbit_pose

    app, ctx = make_app(tmp_path)
    app.state.stereo_settings = StereoSettings(eye_width=96, eye_height=64, render_in=render_in)  # type: ignore[arg-type]
    v = ctx.store.latest_version()
    assert v is not None
    ctx.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
    try:
        with serve_in_thread(app, loop="asyncio") as url:
            client = StereoClient(url, "dev-operator", timeout_s=120)  # the render process's start, loaded
            runner = threading.Thread(
                target=lambda: asyncio.run(client.run(lambda i: orbit_pose(i, deg_per_pose=4.0), 60.0, 20.0)),
                daemon=True,
            )
            runner.start()
            deadline = time.monotonic() + 120
            while len(client.frames) < 4 and time.monotonic() < deadline and runner.is_alive():
                time.sleep(0.05)
            assert len(client.frames) >= 4, (client.errors, client.host_stats[-3:])
            sessions = set(app.state.stereo_sessions)
            assert len(sessions) == 1
            proc = getattr(app.state, "stereo_process", None)
            assert (proc is not None) == (render_in == "process")
        # the server has stopped: its session is closed, the client saw the channel go
        (session,) = sessions
        assert session.closed
        if render_in == "thread":
            assert session.pc.connectionState == "closed"
        else:  # the render process was stopped with the app
            # it exits on the end of its stdin (0); a render process too starved to finish within 5 s is
            # killed (-9) so that the shutdown stays bounded
            assert proc is not None and not proc.alive and proc.exit_codes in ([0], [-9])
        assert not app.state.stereo_sessions
        runner.join(15)
        assert not runner.is_alive()
    finally:
        ctx.store.close()
    first, last = client.frames[0], client.frames[-1]
    for f in (first, last):
        left, right = f.eyes
        assert left.shape == (64, 96, 3) and left.std() > 8 and right.std() > 8
        assert np.abs(left.astype(float) - right.astype(float)).mean() > 0.5  # two viewpoints
    assert last.pose > first.pose  # the newest pose is rendered, not a queue of old ones
    assert np.abs(first.eyes[0].astype(float) - last.eyes[0].astype(float)).mean() > 3  # the view turned
    assert all(0 < f.latency_ms < 60_000 for f in client.frames)
    assert client.errors == []


IWER = """
import { XRDevice, metaQuest3 } from "/client/node_modules/iwer/build/iwer.module.js";
const d = new XRDevice(metaQuest3);
d.installRuntime({ forceInstall: true });
window.xrDevice = d;
"""


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (make setup)")
@pytest.mark.skipif(not client_installed(), reason="needs the client's npm packages (make setup)")
def test_remote_stereo_is_the_view_in_an_emulated_headset(live: Live) -> None:
    """In an emulated Quest (npm iwer) the host's eyes are drawn on one quad per eye, each seen by its eye
    only (XR layers 1 and 2), head-locked 1 m in front of that eye and filling its field of view; the host
    renders from the XR views' poses."""
    with _operator_page(live) as (page, errors):
        page.add_script_tag(type="module", content=IWER)
        page.wait_for_function("window.xrDevice !== undefined", timeout=60_000)
        page.evaluate("window.cogreal.setupXR()")
        page.locator("#enter-xr").wait_for(state="visible", timeout=60_000)
        page.check("#remote-stereo")  # chosen on the page, then the headset goes on
        page.wait_for_function(
            "window.cogreal.stereo && window.cogreal.stereo.frames[1] >= 1", timeout=120_000
        )
        page.click("#enter-xr")
        page.wait_for_function("window.cogreal.state.xr === true", timeout=60_000)
        page.wait_for_function(
            "window.cogreal.stereo && window.cogreal.stereo.frames[0] >= 2 && window.cogreal.stereo.frames[1] >= 2"
            " && (window.cogreal.state.stereoXrDraws || 0) > 6",
            timeout=180_000,
        )
        q = page.evaluate("""() => window.cogreal.eyeQuads.map((m) => {
            const w = new m.position.constructor(), c = new m.position.constructor();
            m.getWorldPosition(w); m.parent.getWorldPosition(c);
            return { visible: m.visible, mask: m.layers.mask, dist: w.distanceTo(c),
                     texW: m.material.map.image.width, scale: [m.matrix.elements[0], m.matrix.elements[5]] };
        })""")
        assert [x["visible"] for x in q] == [True, True]
        assert [x["mask"] for x in q] == [2, 4]  # layer 1: the left eye only; layer 2: the right
        assert all(0.95 < x["dist"] < 1.1 for x in q), q  # 1 m ahead of each eye (eyes ~3 cm off the head)
        assert all(x["texW"] == 128 for x in q)  # the host's eye frames
        assert all(x["scale"][0] > 0.5 and x["scale"][1] > 0.5 for x in q)  # a field of view, not a dot
        st = page.evaluate("window.cogreal.stereo")
        assert st["errors"] == [] and not errors, (st["errors"], errors)
        OUT.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(OUT / "remote-stereo-xr.png"))


def test_max_fps_caps_the_frames_a_session_renders(tmp_path: Path) -> None:
    """``StereoSettings.max_fps``: a head sending 20 poses a second gets at most that many frames a second,
    each from the newest pose."""
    import asyncio
    import time

    from live_http import serve_in_thread

    from server.streaming.stereo_client import StereoClient, orbit_pose

    app, ctx = make_app(tmp_path)
    app.state.stereo_settings = StereoSettings(eye_width=48, eye_height=32, max_fps=2.0, render_in="thread")
    v = ctx.store.latest_version()
    assert v is not None
    ctx.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
    try:
        with serve_in_thread(app, loop="asyncio") as url:
            warm = StereoClient(url, "dev-operator", timeout_s=120)  # the first render compiles; not counted
            asyncio.run(warm.run(orbit_pose, 3.0, 20.0))
            assert warm.frames, warm.errors
            client = StereoClient(url, "dev-operator")
            t0 = time.perf_counter()
            asyncio.run(client.run(orbit_pose, 4.0, 20.0))
            dt = time.perf_counter() - t0
    finally:
        ctx.store.close()
    n = len(client.frames)
    assert 3 <= n <= 2.0 * dt + 1, (n, dt)
    poses = [f.pose for f in client.frames]
    assert poses == sorted(poses) and poses[-1] - poses[0] >= 20  # newest poses, not every pose queued
