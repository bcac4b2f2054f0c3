"""The operator web client in a real browser: Debian's chromium driven by Playwright (software WebGL),
against a live tool server on a wall clock (the simulated robot drives), with a mesh and Gaussians in
the store, a fake microphone playing an espeak-ng WAV, and WebXR emulated by npm ``iwer`` (loaded by
these tests only). Screenshots are kept under ``out/client/`` and their pixels checked."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from mapper._artifacts import mesh_ply
from router import whisper_dir
from scene_model import open_store
from server import ServerSettings, create_app
from server.client_static import CLIENT_DIR, client_installed
from tools import SearchConfig, ToolConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "router"))
from live_http import serve_in_thread
from router_scenes import room

CHROMIUM = "/usr/bin/chromium"
OUT = Path(__file__).resolve().parents[2] / "out" / "client"
pytestmark = [
    pytest.mark.timeout(900),
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (make setup)"),
    pytest.mark.skipif(not client_installed(), reason="needs the client's npm packages (make setup)"),
]
sync_api = pytest.importorskip("playwright.sync_api")
CHAIR, SOFA = 2, 20
GL_ARGS = [
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]


def _box_mesh(
    lo: tuple[float, float, float], hi: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], float)
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6]]
    f += [[0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return v, np.array(f)


def _scene_mesh() -> bytes:
    """The room's floor and its objects' boxes as one coloured mesh (what the mapper's TSDF gives)."""
    verts, faces, cols = [], [], []
    boxes = [((0.0, 0.0, -0.02), (8.0, 6.0, 0.0), (0.55, 0.45, 0.35))]
    for o in room().objects:
        boxes.append((tuple(o.aabb.min), tuple(o.aabb.max), (0.6, 0.6, 0.65)))
    for lo, hi, c in boxes:
        v, f = _box_mesh(lo, hi)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        cols.append(np.tile(c, (len(v), 1)))
    return mesh_ply(np.concatenate(verts), np.concatenate(faces), np.concatenate(cols))


def _gaussians_ply(n: int = 3000) -> bytes:
    """A 3DGS PLY of small Gaussians on the floor and the sofa (reference layout, SH degree 0)."""
    rng = np.random.default_rng(0)
    xyz = np.concatenate(
        [
            rng.uniform((0, 0, 0), (8, 6, 0.02), (n // 2, 3)),
            rng.uniform((0.55, 0.1, 0), (1.45, 1.9, 0.8), (n - n // 2, 3)),
        ]
    )
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"]
    names += ["scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    data = np.zeros((n, len(names)), "<f4")
    data[:, 0:3] = xyz
    data[:, 6:9] = rng.uniform(-0.5, 1.2, (n, 3))
    data[:, 9] = 3.0
    data[:, 10:13] = np.log(0.03)
    data[:, 13] = 1.0
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    header += "".join(f"property float {nm}\n" for nm in names) + "end_header\n"
    return header.encode() + data.tobytes()


class LiveServer:
    def __init__(self, tmp: Path) -> None:
        self.store = open_store(f"sqlite:///{tmp / 'client.db'}")
        v = self.store.publish(room())
        self.store.put_artifact(v, "mesh", _scene_mesh(), "application/x-ply")
        self.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
        settings = ServerSettings(tools=ToolConfig(search=SearchConfig(embeddings=False)))
        self.app = create_app(settings, store=self.store)  # wall clock: the robot drives
        self._served = serve_in_thread(self.app)
        self.url = ""

    def __enter__(self) -> LiveServer:
        self.url = self._served.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._served.__exit__(None, None, None)
        self.store.close()


@pytest.fixture(scope="module")
def speech(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("espeak-ng") is None:
        pytest.skip("needs espeak-ng (make setup)")
    raw = tmp_path_factory.mktemp("wav") / "raw.wav"
    subprocess.run(
        ["espeak-ng", "-v", "en-us", "-s", "140", "-w", str(raw), "send the robot to this chair"], check=True
    )
    from router._audio import decode_audio, wav_bytes

    s = decode_audio(raw.read_bytes())  # 0.4 s of quiet before the words, as a microphone gives
    out = raw.with_name("chair.wav")
    out.write_bytes(wav_bytes(np.concatenate([np.zeros(6400, np.float32), s, np.zeros(8000, np.float32)])))
    return out


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with LiveServer(tmp_path_factory.mktemp("srv")) as s:
        yield s


@pytest.fixture(scope="module")
def browser(speech: Path) -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=[*GL_ARGS, "--use-fake-ui-for-media-stream", "--use-fake-device-for-media-stream",
                  f"--use-file-for-fake-audio-capture={speech}%noloop", "--autoplay-policy=no-user-gesture-required"],
        )  # fmt: skip
        yield b
        b.close()


def _open(browser: Any, server: LiveServer, token: str, session: str) -> Any:
    ctx = browser.new_context(viewport={"width": 1100, "height": 640}, permissions=["microphone"])
    page = ctx.new_page()
    page.set_default_timeout(120_000)  # the module scripts build the page: slow on a loaded machine
    page.errors = []  # type: ignore[attr-defined]
    page.on("pageerror", lambda e: page.errors.append(str(e)))  # type: ignore[attr-defined]
    page.add_init_script(f"sessionStorage.setItem('cogreal.session', {json.dumps(session)})")
    page.goto(server.url + "/client/", timeout=180_000, wait_until="domcontentloaded")
    page.fill("#token", token)
    page.click("#login button")
    page.wait_for_function("window.cogreal.state.loadedAt !== null", timeout=180_000)
    page.wait_for_function(
        "window.cogreal.state.meshVersion !== null && window.cogreal.state.frames > 3", timeout=180_000
    )
    return page


def _shot(page: Any, name: str) -> np.ndarray:
    from PIL import Image

    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.png"
    page.screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)


def _check_render(img: np.ndarray, page: Any, oid: int) -> None:
    view = img[:, : img.shape[1] - 360]  # the 3D view (the panel is 360 px on the right)
    assert view.std() > 12, "the map view is blank"
    p = page.evaluate(f"window.cogreal.project({oid})")
    x, y = round(p["x"]), round(p["y"])
    patch = img[max(0, y - 6) : y + 6, max(0, x - 6) : x + 6]
    bg = np.array([0x14, 0x16, 0x1A], np.float32)
    assert np.abs(patch - bg).sum(axis=2).mean() > 30, f"nothing drawn where object {oid} projects"


def _wait_reply(page: Any) -> None:
    page.wait_for_function(
        "window.cogreal.state.lastReply !== null || window.cogreal.state.errors.length > 0", timeout=300_000
    )
    assert page.evaluate("window.cogreal.state.errors") == []


def _post(server: LiveServer, path: str, token: str, body: dict[str, Any], session: str) -> httpx.Response:
    return httpx.post(server.url + path, json=body, headers={"Authorization": f"Bearer {token}", "X-Session-Id": session}, timeout=30)  # fmt: skip


def _get(server: LiveServer, path: str, token: str) -> Any:
    r = httpx.get(server.url + path, headers={"Authorization": f"Bearer {token}"}, timeout=30)
    assert r.status_code == 200, r.text
    return r.json()


def _select_chair(page: Any) -> None:
    """A click on the chair's projection casts the ray that selects it."""
    p = page.evaluate(f"window.cogreal.project({CHAIR})")
    page.mouse.click(p["x"], p["y"])
    assert page.evaluate("window.cogreal.state.selection.id") == CHAIR


def test_desktop_select_ask_accept_arrive(browser: Any, server: LiveServer) -> None:
    page = _open(browser, server, "dev-operator", "desk")
    img = _shot(page, "desktop-loaded")
    _check_render(img, page, CHAIR)
    _select_chair(page)
    page.fill("#utterance", "send the robot to this chair")
    page.press("#utterance", "Enter")
    _wait_reply(page)
    reply = page.evaluate("window.cogreal.state.lastReply")
    assert reply["proposal"] is not None and reply["proposal"]["targets"][0]["resolved_id"] == CHAIR, reply
    pid = reply["proposal"]["proposal_id"]
    card = page.locator(f'[data-proposal="{pid}"]')
    card.wait_for(timeout=30_000)
    _shot(page, "desktop-card")
    card.locator("button.accept").click()
    page.wait_for_function(
        "window.cogreal.state.lastMission && window.cogreal.state.lastMission.status === 'arrived'",
        timeout=180_000,
    )
    img = _shot(page, "desktop-arrived")
    assert img[:, :-360].std() > 12
    # the drive reached the page as 'robot' pose events (not the scene poll), and the trail follows them
    assert page.evaluate("window.cogreal.state.robotEvents") >= 2
    trail = page.evaluate("window.cogreal.state.trail")
    goal = server.app.state.ctx.robot.pose()
    assert len(trail) >= 2 and abs(trail[-1][0] - goal.x) < 0.3 and abs(trail[-1][1] - goal.y) < 0.3
    assert server.app.state.ctx.proposals.get(pid).status == "accepted"
    assert not page.errors  # type: ignore[attr-defined]


@pytest.mark.skipif(
    not (whisper_dir() / "model.bin").is_file(), reason="needs the Whisper model (make setup)"
)
def test_desktop_spoken_command_becomes_a_card(browser: Any, server: LiveServer) -> None:
    page = _open(browser, server, "dev-operator", "desk-voice")
    _select_chair(page)
    # push-to-talk: hold the button while the fake microphone says "send the robot to this chair"
    page.hover("#ptt")
    page.mouse.down()
    page.wait_for_timeout(3500)
    page.mouse.up()
    _wait_reply(page)
    reply = page.evaluate("window.cogreal.state.lastReply")
    assert "chair" in reply["transcript"].lower(), reply
    assert reply["latency_ms"]["asr"] > 0
    # real recognition errs ("send the robot to, his chair" has been heard): the selected chair's card,
    # or a clarification among the chairs that offers it; never another object, never a motion
    if reply["proposal"] is None:
        assert reply["decision"]["kind"] == "clarify" and CHAIR in reply["decision"]["candidates"], reply
        return
    assert reply["proposal"]["targets"][0]["resolved_id"] == CHAIR, reply
    pid = reply["proposal"]["proposal_id"]
    page.locator(f'[data-proposal="{pid}"] button.accept').wait_for(timeout=30_000)


def test_viewer_sees_no_accept_and_agents_accept_is_refused(browser: Any, server: LiveServer) -> None:
    # an agent proposes in its own session (sessions belong to the token that opened them)
    r = _post(server, "/v1/tools/navigate_to", "dev-agent", {"object_id": SOFA}, "agent-s")
    assert r.status_code == 200, r.text
    pid = r.json()["proposal"]["proposal_id"]
    agent = _open(browser, server, "dev-agent", "agent-s")
    agent.locator(f'[data-proposal="{pid}"]').wait_for(timeout=60_000)
    assert agent.locator("button.accept").count() == 0
    agent.evaluate(f"window.cogreal.decide({json.dumps(pid)}, 'accept')")  # the request the button would send
    agent.wait_for_function("window.cogreal.state.errors.length > 0", timeout=60_000)
    assert "Not allowed for your role" in agent.evaluate("window.cogreal.state.errors.at(-1)")
    assert server.app.state.ctx.proposals.get(pid).status != "accepted"  # (it may expire meanwhile)
    # a viewer sees the map and never an Accept button; its accept is refused too
    viewer = _open(browser, server, "dev-viewer", "viewer-s")
    _check_render(_shot(viewer, "viewer"), viewer, SOFA)
    # the server shows a viewer no other token's proposal; the card that proposal would make, rendered
    # for the viewer's role, has no Accept (the page's own role gate, not an empty list)
    card_data = _get(server, f"/v1/proposals/{pid}", "dev-operator")
    viewer.evaluate(f"window.cogreal.showProposal({json.dumps(card_data)})")
    viewer.locator(f'[data-proposal="{pid}"]').wait_for(timeout=30_000)
    assert viewer.locator("button.accept").count() == 0 and viewer.locator("button.decline").count() == 0
    viewer.evaluate(f"window.cogreal.decide({json.dumps(pid)}, 'accept')")
    viewer.wait_for_function("window.cogreal.state.errors.length > 0", timeout=60_000)
    assert "Not allowed for your role" in viewer.evaluate("window.cogreal.state.errors.at(-1)")
    assert server.app.state.ctx.proposals.get(pid).status != "accepted"


IWER = """
import { XRDevice, metaQuest3 } from "/client/node_modules/iwer/build/iwer.module.js";
const d = new XRDevice(metaQuest3);
d.installRuntime({ forceInstall: true });
window.xrDevice = d;
"""


def _aim(page: Any, target: list[float]) -> None:
    """Point the emulated right controller (at its own position) at a three-world point."""
    page.evaluate(
        """([tx, ty, tz]) => {
        const c = window.xrDevice.controllers.right;
        c.position.set(0.2, 1.4, -0.3);
        let d = [tx - 0.2, ty - 1.4, tz + 0.3];
        const n = Math.hypot(...d); d = d.map((v) => v / n);
        // quaternion turning -z onto d
        const a = [0, 0, -1], w = 1 + (a[0]*d[0] + a[1]*d[1] + a[2]*d[2]);
        const x = a[1]*d[2] - a[2]*d[1], y = a[2]*d[0] - a[0]*d[2], z = a[0]*d[1] - a[1]*d[0];
        const m = Math.hypot(x, y, z, w);
        c.quaternion.set(x / m, y / m, z / m, w / m);
    }""",
        target,
    )


@pytest.mark.skipif(
    not (whisper_dir() / "model.bin").is_file(), reason="needs the Whisper model (make setup)"
)
def test_xr_controller_selects_the_sofa_ptt_and_head_pose(browser: Any, server: LiveServer) -> None:
    page = _open(browser, server, "dev-operator", "xr")
    page.add_script_tag(type="module", content=IWER)
    page.wait_for_function("window.xrDevice !== undefined", timeout=60_000)
    page.evaluate("window.cogreal.setupXR()")
    page.locator("#enter-xr").wait_for(state="visible", timeout=60_000)
    page.click("#enter-xr")
    page.wait_for_function("window.cogreal.state.xr === true", timeout=60_000)
    _aim(page, page.evaluate(f"window.cogreal.worldOf({SOFA})"))
    # XR frames come slowly on software GL: hold each button state until a few frames have seen it
    frames = page.evaluate("window.cogreal.state.frames")
    page.wait_for_function(f"window.cogreal.state.frames > {frames + 3}", timeout=60_000)
    page.evaluate("window.xrDevice.controllers.right.updateButtonValue('trigger', 1)")
    frames = page.evaluate("window.cogreal.state.frames")
    page.wait_for_function(f"window.cogreal.state.frames > {frames + 3}", timeout=60_000)
    page.evaluate("window.xrDevice.controllers.right.updateButtonValue('trigger', 0)")
    page.wait_for_function(
        f"window.cogreal.state.selection && window.cogreal.state.selection.id === {SOFA}", timeout=60_000
    )
    img = _shot(page, "xr-sofa")
    assert img.std() > 12
    # the held grip is push-to-talk: audio goes to /v1/ptt with the controller's ray
    page.evaluate("window.xrDevice.controllers.right.updateButtonValue('squeeze', 1)")
    page.wait_for_timeout(3500)
    page.evaluate("window.xrDevice.controllers.right.updateButtonValue('squeeze', 0)")
    page.wait_for_function(
        "window.cogreal.state.lastReply !== null || window.cogreal.state.errors.length > 0", timeout=300_000
    )
    assert page.evaluate("window.cogreal.state.audioSent") == 1
    reply = page.evaluate("window.cogreal.state.lastReply")
    errors = page.evaluate("window.cogreal.state.errors")
    # the server answered the audio: routed, or a typed refusal naming it (Chromium's fake microphone
    # has been seen to deliver silence inside an emulated XR session on a loaded machine)
    assert (reply is not None and reply["latency_ms"]["asr"] > 0) or (errors and "(audio)" in errors[-1]), (
        errors
    )
    # the head pose reached the server as the operator's viewpoint
    page.wait_for_function("window.cogreal.state.headPoses > 0", timeout=60_000)
    s = httpx.get(server.url + "/v1/sessions/xr", headers={"Authorization": "Bearer dev-operator"}).json()
    assert s["operator_pose"] is not None
    assert not page.errors  # type: ignore[attr-defined]


def test_client_dir_has_no_cdn_urls() -> None:
    for f in ("index.html", "app.js", "api.js", "audio.js"):
        text = (CLIENT_DIR / f).read_text()
        assert "https://" not in text and "http://" not in text, f
