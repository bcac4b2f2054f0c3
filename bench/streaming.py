"""Scene streaming (3SLR): bytes per Gaussian of the ``.spz`` snapshot and of the deltas, the mapper's
encode time, deltas per second through a real server and WebSocket, resync after dropped frames, and the
operator client's frame rate in headless Chromium with the stream applied to Spark.

    python bench/streaming.py --out out/bench_streaming.json                   # a synthetic map
    python bench/streaming.py --db sqlite:///var/demo.db --out FILE             # the Gaussians cogreal demo mapped
    python bench/streaming.py --gaussians-ply DIR/gaussians.ply --out FILE     # those of cogreal map --out DIR

Deltas are made the way the online optimiser changes a map between two publishes: ``--moved`` of the
Gaussians take an Adam-sized step (means by ``--step`` metres, colours, opacities, scales), ``--churn`` are
pruned and as many seeded. Remote stereo (RSIS): the client's remote-stereo mode with the view turning by
itself (``#orbit``), the host rendering both eyes of the same map at ``--eye`` pixels with the mapper's CPU
rasterizer (gsplat on CUDA), JPEG over a WebRTC data channel; latency is pose sent -> the right eye's
frame decoded in the page. ``--parts ingest``: the mapper's ingest rate in ``cogreal demo``'s layout with
and without one RSIS and one 3SLR client connected (``bench/_stream_ingest.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "server"))
sys.path.insert(0, str(ROOT / "tests" / "tools"))

from _stream_ingest import PassConfig, bench_ingest  # noqa: E402

GL_ARGS = [
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]


def _source(args: argparse.Namespace) -> tuple[dict[str, np.ndarray], str]:
    from mapper.gaussians import GaussianModel, arrays_of
    from scene_model import open_store

    if args.gaussians_ply:  # e.g. the gaussians.ply of `cogreal map <dataset> --out DIR`
        g = arrays_of(GaussianModel.load_ply(Path(args.gaussians_ply)))
        return {
            f: getattr(g, f) for f in ("means", "log_scales", "quats", "opacity_logits", "sh_dc")
        }, args.gaussians_ply
    if args.db:
        store = open_store(args.db)
        art = store.get_artifact("gaussians")
        store.close()
        if art is None:
            raise SystemExit(f"error: {args.db} has no Gaussians (run cogreal demo first)")
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / "g.ply").write_bytes(art.data)
            g = arrays_of(GaussianModel.load_ply(Path(d) / "g.ply"))
        return {
            f: getattr(g, f) for f in ("means", "log_scales", "quats", "opacity_logits", "sh_dc")
        }, args.db
    r = np.random.default_rng(0)
    n = args.gaussians
    # a room-sized cloud of small Gaussians, as the mapper seeds them on surfaces
    p = {
        "means": np.c_[r.uniform(0, 8, n), r.uniform(0, 6, n), r.uniform(0, 2.5, n)].astype(np.float32),
        "log_scales": np.log(r.uniform(0.005, 0.04, (n, 3))).astype(np.float32),
        "quats": r.normal(size=(n, 4)).astype(np.float32),
        "opacity_logits": r.normal(1.0, 1.0, n).astype(np.float32),
        "sh_dc": r.normal(0, 0.6, (n, 3)).astype(np.float32),
    }
    return p, f"synthetic ({n} Gaussians)"


class Evolver:
    def __init__(self, p: dict[str, np.ndarray], args: argparse.Namespace, store: object) -> None:
        from splat_fixture import Mapper

        self.m = Mapper(store, n=len(p["means"]))  # type: ignore[arg-type]
        self.m.p = {k: v.copy() for k, v in p.items()}
        self.args = args
        self.rng = np.random.default_rng(1)

    def step(self) -> None:
        m, a, r = self.m, self.args, self.rng
        n = len(m.ids)
        k = int(n * a.moved)
        rows = r.choice(n, k, replace=False)
        m.p["means"][rows] += r.normal(0, a.step, (k, 3)).astype(np.float32)
        m.p["sh_dc"][rows] += r.normal(0, 0.02, (k, 3)).astype(np.float32)
        m.p["opacity_logits"][rows] += r.normal(0, 0.05, k).astype(np.float32)
        m.p["log_scales"][rows] += r.normal(0, 0.02, (k, 3)).astype(np.float32)
        c = int(n * a.churn)
        keep = np.ones(n, bool)
        keep[r.choice(n, c, replace=False)] = False
        src = r.choice(np.flatnonzero(keep), c)
        for f in m.p:
            m.p[f] = np.concatenate([m.p[f][keep], m.p[f][src]])
        m.ids = np.concatenate([m.ids[keep], np.arange(m.next_id, m.next_id + c)])
        m.inst = np.concatenate([m.inst[keep], np.full(c, -1)])
        m.next_id += c


def bench_bytes(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    from mapper.gaussians import GaussianArrays, SplatPublisher
    from scene_model import DeltaHeader, SplatsHeader

    pub = SplatPublisher()
    n = len(p["means"])

    def arrays(e: Evolver) -> GaussianArrays:
        return GaussianArrays(**e.m.p, sh_rest=np.zeros((len(e.m.ids), 0, 3), np.float32))

    e = Evolver(p, args, None)
    t0 = time.perf_counter()
    first = pub.publish(1, arrays(e), e.m.ids, e.m.inst)
    snap_ms = (time.perf_counter() - t0) * 1000
    h = SplatsHeader.parse(first.snapshot)
    per_changed, encode_ms, changed = [], [], []
    for v in range(2, 2 + args.deltas):
        e.step()
        t0 = time.perf_counter()
        out = pub.publish(v, arrays(e), e.m.ids, e.m.inst)
        encode_ms.append((time.perf_counter() - t0) * 1000)
        assert out.delta is not None
        d = DeltaHeader.parse(out.delta)
        nrec = d.n_added + d.n_changed
        per_changed.append((len(out.delta) - d.SIZE - 4 * d.n_removed - 8 * d.n_relabel) / max(1, nrec))
        changed.append((d.n_added, d.n_changed, d.n_removed, len(out.delta)))
    return {
        "snapshot_gaussians": n,
        "spz_bytes": h.spz_bytes,
        "spz_bytes_per_gaussian": h.spz_bytes / n,
        "snapshot_bytes_per_gaussian": len(first.snapshot) / n,  # + persistent id and object id
        "snapshot_encode_ms": snap_ms,
        "delta_bytes_per_changed_gaussian": statistics.mean(per_changed),
        "delta_bytes_p50": statistics.median(c[3] for c in changed),
        "delta_changed_p50": statistics.median(c[1] for c in changed),
        "delta_added_removed_p50": [
            statistics.median(c[0] for c in changed),
            statistics.median(c[2] for c in changed),
        ],
        "delta_encode_ms_p50": statistics.median(encode_ms),
    }


def bench_stream(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    """Deltas per second and resync through a real uvicorn and WebSocket (a Python client), then the
    browser's frame rate with the stream applied to Spark."""
    import websockets.sync.client as wsc
    from server_fixture import make_app, serve
    from splat_fixture import Mirror

    from server.streaming import FRAME, KIND_SNAPSHOT, StreamSettings

    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as d:
        app, ctx = make_app(Path(d))
        app.state.stream_settings = StreamSettings(poll_s=0.02, tick_s=0.5, client_queue=256)
        gen = serve(app, ctx)
        live = next(gen)
        try:
            e = Evolver(p, args, ctx.store)
            e.m.publish()
            url = live.url.replace("http", "ws") + "/v1/stream"
            with wsc.connect(
                url, additional_headers={"Authorization": "Bearer dev-viewer"}, max_size=2**28
            ) as ws:
                m = Mirror()
                json.loads(ws.recv(timeout=10))

                def drain(version: int, drop: float, rng: np.random.Generator) -> None:
                    """Apply frames until ``version``; a lost frame (a seq gap, or a tick past the last
                    seq) asks for a resync, and deltas are skipped until its snapshot comes."""
                    waiting = False
                    while m.version != version or waiting:
                        msg = ws.recv(timeout=30)
                        if isinstance(msg, str):
                            t = json.loads(msg)
                            if t["type"] == "tick" and t["seq"] > m.seq and not waiting:
                                waiting = True
                                ws.send(json.dumps({"type": "resync"}))
                            continue
                        kind, _, _, seq, *_ = FRAME.unpack_from(msg)
                        if kind != KIND_SNAPSHOT and drop and rng.random() < drop:
                            continue  # lost on the way
                        gap = seq != m.seq + 1
                        m.seq = seq - 1
                        if kind == KIND_SNAPSHOT:
                            waiting = False
                        elif gap or waiting:
                            m.seq = seq
                            if not waiting:
                                waiting = True
                                ws.send(json.dumps({"type": "resync"}))
                            continue
                        m.apply(msg)

                drain(e.m.version, 0, np.random.default_rng(0))
                t0 = time.perf_counter()
                for _ in range(args.stream_deltas):
                    e.step()
                    e.m.publish()
                publish_s = time.perf_counter() - t0
                drain(e.m.version, 0, np.random.default_rng(0))
                total_s = time.perf_counter() - t0
                ok_plain = m.checksum() == e.m.checksum()
                out["deltas_per_s"] = args.stream_deltas / total_s
                out["deltas_per_s_note"] = (
                    "mapper publish (encode + 2 store writes) -> hub poll -> WebSocket -> Python client applies; "
                    f"publishing alone took {publish_s:.2f} s"
                )
                trials, ok = 0, 0
                rng = np.random.default_rng(7)
                for _ in range(args.resync_trials):
                    for _ in range(10):
                        e.step()
                        e.m.publish()
                    drain(e.m.version, 0.1, rng)
                    trials += 1
                    ok += int(m.checksum() == e.m.checksum())
                out["resync_ok"] = ok / trials if trials else None
                out["resync_trials"] = trials
                out["checksum_ok_without_drops"] = ok_plain
            out.update(_browser_fps(live.url, args, e))
        finally:
            gen.close()
    return out


def _browser_fps(url: str, args: argparse.Namespace, e: Evolver) -> dict[str, object]:
    from playwright.sync_api import sync_playwright

    from server.client_static import client_installed

    if not client_installed() or not Path("/usr/bin/chromium").exists():
        return {"client_fps_3slr": None, "client_fps_note": "no chromium or client packages"}
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=GL_ARGS)
        try:
            page = b.new_page(viewport={"width": 1280, "height": 720})
            page.add_init_script("sessionStorage.setItem('cogreal.token', 'dev-operator')")
            page.goto(url + "/client/#continuous")
            page.wait_for_function(
                f"window.cogreal && window.cogreal.stream && window.cogreal.stream.version === {e.m.version}",
                timeout=180_000,
            )
            page.wait_for_timeout(1500)
            samples = []
            for _ in range(int(args.fps_seconds)):
                e.step()
                e.m.publish()  # deltas keep arriving while it renders
                page.wait_for_timeout(1000)
                samples.append(page.evaluate("window.cogreal.state.fps"))
            lag = page.evaluate("window.cogreal.stream.lagMs")
            resident = page.evaluate("window.cogreal.stream.resident.size")
        finally:
            b.close()
    return {
        "client_fps_3slr": statistics.median(samples),
        "client_fps_samples": samples,
        "client_resident": resident,
        "client_lag_ms_last": lag,
        "client_renderer": "headless Chromium, SwiftShader (software WebGL2), 1280x720, a delta a second",
    }


def _ply(p: dict[str, np.ndarray]) -> bytes:
    import torch

    from mapper.gaussians import GaussianModel

    m = GaussianModel()
    m.means = torch.from_numpy(p["means"])
    m.log_scales = torch.from_numpy(p["log_scales"])
    m.quats = torch.from_numpy(p["quats"])
    m.opacity_logits = torch.from_numpy(p["opacity_logits"])
    m.sh_dc = torch.from_numpy(p["sh_dc"])[:, None, :]
    m.sh_rest = torch.zeros(len(p["means"]), 0, 3)
    with tempfile.TemporaryDirectory() as d:
        m.save_ply(Path(d) / "g.ply")
        return (Path(d) / "g.ply").read_bytes()


def bench_rsis(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    from playwright.sync_api import sync_playwright
    from server_fixture import make_app, serve

    from server.streaming import StereoSettings

    w, h = (int(x) for x in args.eye.split("x"))
    with tempfile.TemporaryDirectory() as d:
        app, ctx = make_app(Path(d))
        app.state.stereo_settings = StereoSettings(eye_width=w, eye_height=h)
        v = ctx.store.latest_version()
        assert v is not None
        ctx.store.put_artifact(v, "gaussians", _ply(p), "application/x-ply")
        gen = serve(app, ctx, loop="asyncio")
        live = next(gen)
        try:
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=[
                    *GL_ARGS, "--allow-loopback-in-peer-connection", "--disable-features=WebRtcHideLocalIpsWithMdns"])  # fmt: skip
                page = b.new_page(viewport={"width": 1000, "height": 600})
                page.add_init_script("sessionStorage.setItem('cogreal.token', 'dev-operator')")
                page.goto(live.url + "/client/?nostream#orbit")
                page.wait_for_function("window.cogreal.state.loadedAt !== null", timeout=120_000)
                page.check("#remote-stereo")
                page.wait_for_function(
                    "window.cogreal.stereo && window.cogreal.stereo.frames[1] >= 3", timeout=300_000
                )
                f0 = page.evaluate("[window.cogreal.stereo.frames[1], window.cogreal.stereo.latencies.length, "
                                   "window.cogreal.stereo.hostRenderMs.length]")  # fmt: skip
                t0 = time.perf_counter()
                page.wait_for_timeout(args.rsis_seconds * 1000)
                dt = time.perf_counter() - t0
                st = page.evaluate("window.cogreal.stereo")
                b.close()
        finally:
            gen.close()
    lat = st["latencies"][f0[1] :]
    ren = st["hostRenderMs"][f0[2] :]

    def q(xs: list[float], k: float) -> float | None:
        return float(np.percentile(xs, k)) if xs else None

    return {
        "rsis_fps": (st["frames"][1] - f0[0]) / dt,
        "rsis_eye_resolution": f"{w}x{h}",
        "rsis_latency_ms_p50": q(lat, 50),
        "rsis_latency_ms_p90": q(lat, 90),
        "rsis_host_render_ms_p50": q(ren, 50),  # both eyes
        "rsis_frames": st["frames"][1] - f0[0],
        "rsis_gaussians": len(p["means"]),
        "rsis_note": "host: the display renderer (numba, early termination), JPEG q80, aiortc data channel; client: "
        "headless Chromium on the same machine (loopback)",
    }


def _orbit(p: dict[str, np.ndarray], args: argparse.Namespace) -> Callable[[int], dict[str, Any]]:
    """The head's orbit: the synthetic room's (2 m around (4, 3, 1.2)); for a mapped scene, around the
    median of its Gaussians at half the spread of their central 80 % (0.5-3 m)."""
    from server.streaming.stereo_client import orbit_pose

    if not (args.gaussians_ply or args.db):
        return orbit_pose
    m = p["means"].astype(np.float64)
    c = np.median(m, axis=0)
    spread = np.percentile(m[:, :2], 90, axis=0) - np.percentile(m[:, :2], 10, axis=0)
    r = float(np.clip(0.5 * spread.max(), 0.5, 3.0))
    centre = (float(c[0]), float(c[1]), float(c[2]))
    return lambda i: orbit_pose(i, centre=centre, radius=r)


def bench_rsis_python(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    """RSIS host side without a browser on the same cores: the aiortc client of
    ``server.streaming.stereo_client`` sends head poses at 60 Hz and decodes both eyes."""
    import asyncio

    from server_fixture import make_app, serve_in_thread

    from server.streaming import StereoSettings
    from server.streaming.stereo_client import StereoClient

    w, h = (int(x) for x in args.eye.split("x"))
    with tempfile.TemporaryDirectory() as d:
        app, ctx = make_app(Path(d))
        app.state.stereo_settings = StereoSettings(eye_width=w, eye_height=h)
        v = ctx.store.latest_version()
        assert v is not None
        ctx.store.put_artifact(v, "gaussians", _ply(p), "application/x-ply")
        try:
            with serve_in_thread(app, loop="asyncio") as url:
                head = _orbit(p, args)
                warm = StereoClient(url, "dev-operator")  # JIT compile and the first model load
                asyncio.run(warm.run(head, 3.0))
                client = StereoClient(url, "dev-operator")
                t0 = time.perf_counter()
                frames = asyncio.run(client.run(head, float(args.rsis_seconds)))
                dt = time.perf_counter() - t0
        finally:
            ctx.store.close()
    lat = [f.latency_ms for f in frames[2:]]
    ren = [float(s["render_ms"]) for s in client.host_stats[2:] if s.get("type") == "frame"]

    def q(xs: list[float], k: float) -> float | None:
        return float(np.percentile(xs, k)) if xs else None

    return {
        "rsis_py_fps": len(frames) / dt,
        "rsis_py_latency_ms_p50": q(lat, 50),
        "rsis_py_latency_ms_p90": q(lat, 90),
        "rsis_py_host_render_ms_p50": q(ren, 50),
        "rsis_py_frames": len(frames),
        "rsis_py_note": "client: server.streaming.stereo_client (aiortc, PIL decode) in the bench process; "
        "host: the display renderer (numba, early termination), JPEG q80",
    }


@contextlib.contextmanager
def _host_eyes(p: dict[str, np.ndarray], w: int, h: int) -> Iterator[Callable[[dict[str, Any]], np.ndarray]]:
    """The remote-stereo host renderer over the Gaussians ``p`` in a throw-away store (the tests' room as
    its Scene Model): yields ``render(eye) -> [h, w, 3] uint8``, the eye's JPEG as the page decodes it."""
    import io

    from PIL import Image

    from scene_model import open_store
    from server.streaming._stereo import EyePose, StereoRenderer

    sys.path.insert(0, str(ROOT / "tests" / "tools"))
    from scene_fixture import publish

    with tempfile.TemporaryDirectory() as d:
        store = open_store(f"sqlite:///{Path(d) / 'host.db'}")
        try:
            publish(store, 1)
            v = store.latest_version()
            assert v is not None
            store.put_artifact(v, "gaussians", _ply(p), "application/x-ply")
            r = StereoRenderer(store, "default", w, h)

            def render(eye: dict[str, Any]) -> np.ndarray:
                jpeg = r.render(EyePose(**eye))[0]
                return np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"))

            yield render
        finally:
            store.close()


def bench_reproject(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    """The page's late-frame reprojection on the map: a frame rendered from the head pose of ``d`` degrees
    ago, shown stale vs warped to the current pose, against the true render (mean absolute error over the
    pixels the warped frame covers, 0-255), for head turns of 1, 2, 5 and 10 degrees (yaw and pitch)."""
    from server.streaming._reproject import reproject
    from server.streaming.stereo_client import orbit_pose

    w, h = (int(x) for x in args.eye.split("x"))
    out: dict[str, dict[str, float]] = {}
    with _host_eyes(p, w, h) as eye_rgb:

        def render(m: list[float], fov: float) -> np.ndarray:
            return eye_rgb({"matrix": m, "fov_y_deg": fov})

        for deg in (1.0, 2.0, 5.0, 10.0):
            stale, warped = [], []
            for k in range(6):
                base = orbit_pose(k * 20, deg_per_pose=1.0)["eyes"][0]
                M = np.asarray(base["matrix"], float).reshape(4, 4).T
                a, b = np.radians(deg * 0.8), np.radians(deg * 0.6)  # yaw and pitch of the head turn
                Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
                Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
                M[:3, :3] = M[:3, :3] @ Ry @ Rx  # yaw about the camera's up axis, then pitch
                now = M.T.reshape(-1).tolist()
                old, truth = render(base["matrix"], base["fov_y_deg"]), render(now, base["fov_y_deg"])
                warp = reproject(old, base["matrix"], now, base["fov_y_deg"])
                cover = (
                    reproject(np.full_like(old, 255), base["matrix"], now, base["fov_y_deg"])[..., 0] > 250
                )
                t = truth.astype(np.float32)
                stale.append(float(np.abs(old.astype(np.float32) - t)[cover].mean()))
                warped.append(float(np.abs(warp.astype(np.float32) - t)[cover].mean()))
            out[f"{deg:g}"] = {
                "stale_mae": statistics.median(stale),
                "reprojected_mae": statistics.median(warped),
            }
    return {"reproject_mae_by_turn_deg": out, "reproject_note": "median over 6 poses of the orbit; MAE 0-255"}


def bench_codec(p: dict[str, np.ndarray], args: argparse.Namespace) -> dict[str, object]:
    """JPEG (what RSIS sends) vs H.264 (aiortc's own ``H264Encoder``, libx264 through PyAV, as a video
    track would use it) on both eyes side by side of an orbit over the map: encode ms and bytes per frame."""
    import fractions
    import io
    import time as _time

    import av
    from aiortc.codecs.h264 import H264Encoder
    from PIL import Image

    from server.streaming.stereo_client import orbit_pose

    w, h = (int(x) for x in args.eye.split("x"))
    frames = []
    with _host_eyes(p, w, h) as eye_rgb:
        for i in range(60):  # 2 s of a head turning at 30 deg/s, 30 fps
            eyes = orbit_pose(i, deg_per_pose=1.0)["eyes"]
            frames.append(np.concatenate([eye_rgb(e) for e in eyes], 1))
    jpeg_ms, jpeg_b = [], []
    for f in frames:
        t0 = _time.perf_counter()
        for half in (f[:, :w], f[:, w:]):
            buf = io.BytesIO()
            Image.fromarray(half).save(buf, format="JPEG", quality=80)
            jpeg_b.append(buf.tell())
        jpeg_ms.append((_time.perf_counter() - t0) * 1000)
    enc = H264Encoder()
    h264_ms, h264_b = [], []
    for i, f in enumerate(frames):
        vf = av.VideoFrame.from_ndarray(f, format="rgb24").reformat(format="yuv420p")
        vf.pts, vf.time_base = i * 3000, fractions.Fraction(1, 90000)
        t0 = _time.perf_counter()
        packets, _ = enc.encode(vf)
        h264_ms.append((_time.perf_counter() - t0) * 1000)
        h264_b.append(sum(len(x) for x in packets))
    return {
        "codec_frame": f"{2 * w}x{h} (both eyes)",
        "jpeg_q80_encode_ms_p50": statistics.median(jpeg_ms),
        "jpeg_q80_bytes_per_frame_p50": 2 * statistics.median(jpeg_b),
        "h264_encode_ms_p50": statistics.median(h264_ms[1:]),
        "h264_bytes_per_frame_p50": statistics.median(h264_b[1:]),
        "h264_first_frame_bytes": h264_b[0],
        "codec_note": "H.264: aiortc.codecs.h264.H264Encoder (libx264 via PyAV, its default bitrate); frames "
        "rendered first, encode timed alone",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None, help="a store with a Gaussians artefact (default: synthetic)")
    ap.add_argument(
        "--gaussians-ply", default=None, help="a Gaussians PLY (cogreal map --out's gaussians.ply)"
    )
    ap.add_argument("--out", default="out/bench_streaming.json")
    ap.add_argument("--gaussians", type=int, default=30_000, help="synthetic map size (the mapper's cap)")
    ap.add_argument("--moved", type=float, default=0.05, help="fraction of Gaussians moved per publish")
    ap.add_argument("--churn", type=float, default=0.005, help="fraction pruned and seeded per publish")
    ap.add_argument("--step", type=float, default=0.002, help="metres, std of a moved Gaussian's step")
    ap.add_argument("--deltas", type=int, default=20)
    ap.add_argument("--stream-deltas", type=int, default=50)
    ap.add_argument("--resync-trials", type=int, default=5)
    ap.add_argument("--fps-seconds", type=float, default=8)
    ap.add_argument(
        "--parts",
        default="3slr,rsis,rsis_py",
        help="any of 3slr, rsis (the client in Chromium), rsis_py (an aiortc client), codec, reproject, ingest "
        "(the mapper's ingest rate with one RSIS + one 3SLR client connected and without); without 3slr --out's 3SLR keys stay",
    )
    ap.add_argument("--eye", default="256x256", help="remote-stereo resolution per eye")
    ap.add_argument("--rsis-seconds", type=int, default=15)
    ap.add_argument(
        "--ingest-frames", type=int, default=600, help="ingest: frames of the bundled room per pass"
    )
    ap.add_argument(
        "--ingest-repeats", type=int, default=3, help="ingest: pairs of passes (without, with clients)"
    )
    ap.add_argument(
        "--ingest-pace", type=float, default=1.0, help="ingest: x the dataset clock (0: flat out)"
    )
    ap.add_argument(
        "--stereo-render-in", choices=["process", "thread"], default="process",
        help="ingest: where the RSIS session renders (StereoSettings.render_in)",
    )  # fmt: skip
    ap.add_argument("--stereo-render-idle", action="store_true", help="ingest: StereoSettings.render_idle")
    ap.add_argument("--stereo-max-fps", type=float, default=None, help="ingest: StereoSettings.max_fps")
    ap.add_argument(
        "--stereo-mesh-cell", type=float, default=None, help="ingest: StereoSettings.mesh_cell_m (metres)"
    )
    ap.add_argument(
        "--stereo-beacon", action="store_true",
        help="ingest: the mapper lights an IngestBeacon, the eyes wait on it (StereoSettings.ingest_beacon)",
    )  # fmt: skip
    ap.add_argument(
        "--clients-nice", type=int, default=0,
        help="ingest: run the stand-in headset this many nice steps below the host (0: the host's priority)",
    )  # fmt: skip
    ap.add_argument(
        "--stereo-render-nice",
        type=int,
        default=19,
        help="ingest: StereoSettings.render_nice (0-19; its default 19)",
    )
    ap.add_argument(
        "--stereo-overlay-period", type=float, default=0.1, help="ingest: StereoSettings.overlay_period_s"
    )
    ap.add_argument(
        "--stream-fallback-poll", type=float, default=None,
        help="ingest: StreamSettings.fallback_poll_s (0.1: the 3SLR hub reads the store ten times a second "
        "as it did before it listened to this process's artefact writes)",
    )  # fmt: skip
    ap.add_argument(
        "--gil-switch-ms", type=float, default=None,
        help="ingest: the host process's GIL switch interval (sys.setswitchinterval; Python's default 5 ms)",
    )  # fmt: skip
    ap.add_argument(
        "--contender", choices=["alu", "mem"], default=None,
        help="ingest: in the passes with clients, a CPU burner (bench/_stream_burner.py) at --clients-nice "
        "instead of the stand-in headset: what taking that much CPU at that priority costs the ingest",
    )  # fmt: skip
    ap.add_argument("--contender-duty", type=float, default=0.3, help="ingest: the burner's share of a core")
    ap.add_argument("--rsis-gaussians", type=int, default=None, help="the first N of the map (default: all)")
    args = ap.parse_args()
    p, source = _source(args)
    load0 = os.getloadavg()
    out: dict[str, object] = {"source": source}
    parts = set(args.parts.split(","))
    if "3slr" in parts:
        out.update(bench_bytes(p, args))
        out.update(bench_stream(p, args))
    elif Path(args.out).is_file():  # keep the 3SLR numbers of an earlier run
        out = {**json.loads(Path(args.out).read_text()), **out}
    if "rsis" in parts:
        sub = {k: v[: args.rsis_gaussians] for k, v in p.items()} if args.rsis_gaussians else p
        out.update(bench_rsis(sub, args))
    if "codec" in parts:
        out.update(bench_codec(p, args))
    if "reproject" in parts:
        out.update(bench_reproject(p, args))
    if "ingest" in parts:
        out.update(
            bench_ingest(
                args.ingest_frames,
                args.ingest_repeats,
                PassConfig(
                    pace=args.ingest_pace or None,
                    render_in=args.stereo_render_in,
                    idle=args.stereo_render_idle,
                    max_fps=args.stereo_max_fps,
                    mesh_cell_m=args.stereo_mesh_cell,
                    beacon=args.stereo_beacon,
                    clients_nice=args.clients_nice,
                    render_nice=args.stereo_render_nice,
                    overlay_period_s=args.stereo_overlay_period,
                    stream_fallback_poll_s=args.stream_fallback_poll,
                    gil_switch_ms=args.gil_switch_ms,
                    contender=args.contender,
                    contender_duty=args.contender_duty,
                ),
            )
        )
    if "rsis_py" in parts:
        sub = {k: v[: args.rsis_gaussians] for k, v in p.items()} if args.rsis_gaussians else p
        out.update(bench_rsis_python(sub, args))
    out.update({
        "load_avg_1m_start": load0[0], "load_avg_1m_end": os.getloadavg()[0], "cpu_count": os.cpu_count(),
    })  # fmt: skip
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
