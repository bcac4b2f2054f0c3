"""The host's mapper ingest rate with and without one RSIS and one 3SLR client connected
(``bench/streaming.py --parts ingest``).

Each pass is ``cogreal demo``'s process layout on a fresh SQLite store: the tool server (``create_app`` on
uvicorn, asyncio loop) in a thread, and ``run_live_mapping`` of the bundled living room (the demo's
``LiveConfig``: Gaussians, the semantic layer, a version every 2 s and the mesh / Gaussians / splat
artefacts every 6 s, frames at the dataset's clock) in another thread of the same process. In a pass *with
clients* a second process (``bench/_stream_clients.py``, a stand-in for the headset) holds one remote-stereo
session (head orbiting the room, 60 poses a second, both eyes decoded) and one ``/v1/stream`` connection
from before the first frame to the last.

Measured as ``mapper.semantics.measure_ingest_fps`` measures the semantic layer's cost: the mapper's
capacity is frames / the time spent in ``Mapper.ingest`` (tracking, fusion, handing the frame to the
optimiser); passes alternate (without, with, with, without, ...) after one unrecorded warm-up pass with
clients, and the result keeps every pass, the paired ratios (with / without, back to back) and a bootstrap
95% interval of their mean. Beside it: the optimiser's steps per second (its thread is the mapper's too),
frames / wall time (the camera's rate when kept), and what the clients received. ``render_in`` is
``StereoSettings.render_in``: the RSIS session in the render process (the default) or in the server;
``idle``: ``StereoSettings.render_idle`` (the render process under SCHED_IDLE).
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mapper.datasets import Frame, Intrinsics, OrbitTrajectory, SyntheticDataset

ROOT = Path(__file__).resolve().parents[1]


class Prerendered(SyntheticDataset):
    """The bundled room as ``cogreal demo`` maps it (``LiveConfig``'s 320x240 orbit), rendered once: a
    camera hands the mapper its frames, the synthetic renderer's time is not the host's."""

    def __init__(self, frames: int) -> None:
        K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(320, 240)
        super().__init__(intrinsics=K, trajectory=OrbitTrajectory(frames=frames))
        self._frames = [super(Prerendered, self)._load(i) for i in range(len(self))]

    def _load(self, index: int) -> Frame:
        return self._frames[index]


def _bootstrap_ci(values: list[float], draws: int = 4000) -> tuple[float, float]:
    if not values:
        return (float("nan"), float("nan"))
    v = np.asarray(values, float)
    means = v[np.random.default_rng(0).integers(0, len(v), (draws, len(v)))].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def _start_peer(cmd: list[str], nice: int, what: str) -> subprocess.Popen[str]:
    """A benchmark peer process ``nice`` steps below the host (0: its priority), once it printed ready."""
    pre = (lambda: os.nice(nice)) if nice > 0 else None
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=ROOT, preexec_fn=pre)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line or not json.loads(line).get("ready"):
        raise RuntimeError(f"{what} did not start")
    return proc


def _start_clients(url: str, centre: tuple[float, float, float], nice: int = 0) -> subprocess.Popen[str]:
    """The stand-in headset; ``nice`` > 0 runs it that many steps below the host (a real headset is a
    device of its own: on this one machine its CPU is the benchmark's, not the host's)."""
    cmd = [sys.executable, str(ROOT / "bench" / "_stream_clients.py"), url,
           "--centre", ",".join(f"{c:.3f}" for c in centre)]  # fmt: skip
    return _start_peer(cmd, nice, "the stream clients")


def _start_burner(kind: str, duty: float, nice: int) -> subprocess.Popen[str]:
    """``bench/_stream_burner.py``: a process that takes ``duty`` of a core, ``nice`` steps below the host."""
    cmd = [sys.executable, str(ROOT / "bench" / "_stream_burner.py"), kind, "--duty", str(duty)]
    return _start_peer(cmd, nice, "the CPU contender")


def _stop_clients(proc: subprocess.Popen[str]) -> dict[str, Any]:
    proc.terminate()
    out, _ = proc.communicate(timeout=60)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    return dict(json.loads(lines[-1])) if lines else {}


def _wait(cond: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.05)


@dataclass(frozen=True)
class PassConfig:
    """What every pass of a run shares (the stand-in headset connected or not is the pass's own)."""

    pace: float | None = 1.0
    render_in: str = "process"
    idle: bool = False
    max_fps: float | None = None
    mesh_cell_m: float | None = None
    beacon: bool = False
    clients_nice: int = 0
    render_nice: int = 19
    overlay_period_s: float = 0.1
    stream_fallback_poll_s: float | None = None
    gil_switch_ms: float | None = None  # sys.setswitchinterval of the host process (None: Python's 5 ms)
    contender: str | None = None  # "alu" / "mem": a CPU burner (bench/_stream_burner.py) instead of clients
    contender_duty: float = 0.3


def one_pass(clients: bool, data: Prerendered, pc: PassConfig) -> dict[str, Any]:
    from live_http import serve_in_thread

    from mapper import IngestBeacon
    from mapper.semantics import LiveConfig, run_live_mapping
    from scene_model import open_store
    from server import ServerSettings, create_app
    from server.streaming import StereoSettings, StreamSettings, hub_of
    from tools import SearchConfig, ToolConfig

    cfg = LiveConfig(pace=pc.pace)
    centre = data.layout.room.center
    got: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        db = f"sqlite:///{Path(d) / 'demo.db'}"
        store = open_store(db)  # created before the mapper opens it, as the demo does
        settings = ServerSettings(
            db_url=db, preload_models=False, tools=ToolConfig(search=SearchConfig(embeddings=False))
        )
        app = create_app(settings, store=store)
        light = IngestBeacon.create() if pc.beacon else None  # both passes of a pair light it alike
        app.state.stereo_settings = StereoSettings(
            render_in=pc.render_in,  # type: ignore[arg-type]
            render_idle=pc.idle,
            max_fps=pc.max_fps,
            mesh_cell_m=pc.mesh_cell_m,
            render_nice=pc.render_nice,
            overlay_period_s=pc.overlay_period_s,
            ingest_beacon=None if light is None else str(light.path),
        )
        if pc.stream_fallback_poll_s is not None:  # the 3SLR hub's reads once a writer here announced one
            app.state.stream_settings = StreamSettings(fallback_poll_s=pc.stream_fallback_poll_s)
        load0 = os.getloadavg()[0]
        with serve_in_thread(app, loop="asyncio") as url:
            if not clients:
                proc = None
            elif pc.contender is not None:
                proc = _start_burner(pc.contender, pc.contender_duty, pc.clients_nice)
            else:
                proc = _start_clients(url, (centre[0], centre[1], 1.2), pc.clients_nice)
            try:
                if proc is not None and pc.contender is None:  # both connected before the first frame
                    _wait(lambda: any(s.frame_id > 0 for s in getattr(app.state, "stereo_sessions", ())),
                          60, "the RSIS session's first frame")  # fmt: skip
                    _wait(lambda: len(hub_of(app).clients) == 1, 60, "the 3SLR client")
                res: dict[str, Any] = {}

                def done(mapper: Any) -> None:
                    res["threads"] = _cpu_by_thread()  # while the mapper's threads are alive
                    t = mapper.timings
                    res["ingest_s"] = t.tracking_s + t.fusion_s + t.submit_s
                    res["ingest_parts_s"] = {  # where the ingest's time went (before_fuse: not in ingest_s)
                        "tracking": round(t.tracking_s, 3), "fusion": round(t.fusion_s, 3),
                        "submit": round(t.submit_s, 3), "before_fuse": round(t.before_fuse_s, 3),
                    }  # fmt: skip
                    res["frames_fused"] = t.frames
                    gm = mapper.gaussians
                    res["optimiser_steps"] = gm.stats.steps if gm is not None else 0

                def run() -> None:
                    res["result"] = run_live_mapping(data, db, config=cfg, on_done=done, beacon=light)

                th = threading.Thread(target=run, name="live-mapping")
                cpu0, thr0 = _cpu_by_role(), _cpu_by_thread()
                th.start()
                th.join()
                cpu1 = _cpu_by_role()
                got["cpu_s"] = {k: round(cpu1.get(k, 0.0) - cpu0.get(k, 0.0), 3) for k in cpu1}
                got["host_threads_cpu_s"] = _thread_delta(thr0, res.get("threads", {}))
                if "result" not in res:
                    raise RuntimeError("the live mapping failed")
                r = res["result"]
                got.update(
                    clients=clients,
                    fps=r.frames / res["ingest_s"],
                    frames=r.frames,
                    ingest_s=round(res["ingest_s"], 3),
                    ingest_parts_s=res["ingest_parts_s"],
                    sustained_fps=round(r.fps, 3),
                    wall_s=round(r.wall_s, 2),
                    optimiser_steps_per_s=round(res["optimiser_steps"] / r.wall_s, 3),
                    versions=len(r.versions),
                    load_avg_1min=round((load0 + os.getloadavg()[0]) / 2, 2),
                )
            finally:
                if proc is not None:
                    got["received"] = _stop_clients(proc)
        store.close()
        if light is not None:
            light.close()
    # threads of this process left running after the pass (the server and the mapper stopped): a thread
    # that outlives its pass costs every later pass
    got["threads_left"] = sorted(t.name for t in threading.enumerate() if t is not threading.main_thread())
    return got


def _cpu_by_thread() -> dict[str, tuple[str, int, float]]:
    """This process's threads: tid -> (name, nice, CPU seconds so far), from /proc (Linux; else empty); a
    Python thread by its ``threading`` name, a native one (torch's, numba's, Open3D's pools) by ``comm``."""
    out: dict[str, tuple[str, int, float]] = {}
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    named = {str(t.native_id): t.name for t in threading.enumerate() if t.native_id is not None}
    for d in Path("/proc/self/task").glob("*") if Path("/proc/self/task").is_dir() else ():
        with contextlib.suppress(OSError, ValueError, IndexError):
            stat = (d / "stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            # after the name: state(0) ... utime(11) stime(12) ... nice(16)
            cpu = (int(fields[11]) + int(fields[12])) / tick
            name = named.get(d.name) or "native:" + stat[stat.index("(") + 1 : stat.rindex(")")]
            out[d.name] = (name, int(fields[16]), cpu)
    return out


def _thread_delta(
    a: dict[str, tuple[str, int, float]], b: dict[str, tuple[str, int, float]]
) -> dict[str, float]:
    """CPU seconds per (thread name, nice) between two ``_cpu_by_thread`` readings (threads summed)."""
    out: dict[str, float] = {}
    for tid, (name, nice, cpu) in b.items():
        d = cpu - a.get(tid, (name, nice, 0.0))[2]
        if d > 0.005:
            key = f"{name}@nice{nice}"
            out[key] = round(out.get(key, 0.0) + d, 3)
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _cpu_by_role() -> dict[str, float]:
    """CPU seconds (user + system) so far of this process (server + mapper), its render process and the
    stand-in headset's process (the clients: on this one machine they take the host's CPU too, which a
    real headset would not)."""
    import psutil

    me = psutil.Process()
    t = me.cpu_times()
    out = {"host_process": t.user + t.system, "render_process": 0.0, "clients_process": 0.0, "other": 0.0}
    for c in me.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            cmd = " ".join(c.cmdline())
            ct = c.cpu_times()
            role = (
                "render_process"
                if "_render_main" in cmd
                else "clients_process"
                if "_stream_clients" in cmd or "_stream_burner" in cmd
                else "other"
            )
            out[role] += ct.user + ct.system
    return out


def bench_ingest(frames: int, repeats: int, pc: PassConfig) -> dict[str, object]:
    sys.path.insert(0, str(ROOT / "tests"))
    if pc.gil_switch_ms is not None:  # how long a thread that wants the GIL waits for its holder at most
        sys.setswitchinterval(pc.gil_switch_ms / 1000.0)
    data = Prerendered(frames)
    warm = Prerendered(min(frames, 60))
    one_pass(True, warm, pc)  # warm-up: compiled kernels, first loads (unrecorded)
    passes: list[dict[str, Any]] = []
    ratios: list[float] = []
    steps_ratios: list[float] = []
    for r in range(max(1, repeats)):
        pair: dict[bool, dict[str, Any]] = {}
        for with_clients in (False, True) if r % 2 == 0 else (True, False):
            p = one_pass(with_clients, data, pc)
            print(json.dumps(p), flush=True)
            pair[with_clients] = p
            passes.append(p)
        ratios.append(pair[True]["fps"] / pair[False]["fps"])
        if pair[False]["optimiser_steps_per_s"] > 0:
            steps_ratios.append(pair[True]["optimiser_steps_per_s"] / pair[False]["optimiser_steps_per_s"])
    on = [p for p in passes if p["clients"]]
    off = [p for p in passes if not p["clients"]]
    return {
        "ingest_fps_clients": statistics.median(p["fps"] for p in on),
        "ingest_fps_alone": statistics.median(p["fps"] for p in off),
        "ingest_ratio": statistics.median(ratios),
        "ingest_ratio_min": min(ratios),
        "ingest_ratio_max": max(ratios),
        "ingest_ratio_ci95": _bootstrap_ci(ratios),
        "optimiser_steps_ratio": statistics.median(steps_ratios) if steps_ratios else None,
        "sustained_fps_clients": statistics.median(p["sustained_fps"] for p in on),
        "sustained_fps_alone": statistics.median(p["sustained_fps"] for p in off),
        "rsis_fps_during_ingest": statistics.median(
            p["received"].get("rsis", {}).get("fps", 0.0) for p in on
        ),
        "ingest_passes": passes,
        "ingest_config": {
            "frames": frames,
            "repeats": repeats,
            **asdict(pc),
            "layout": "cogreal demo: server + live mapping threads in one process, clients in another",
        },
    }
