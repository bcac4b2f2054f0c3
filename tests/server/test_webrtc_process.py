"""Remote stereo's render process (``StereoSettings.render_in="process"``, the default): the offer that
cannot start it gets a typed 503 and the server goes on; the next offer starts it; a render process killed
under a live session ends that session (the caps free up) without touching the server, and the next offer
starts a fresh one; the app's shutdown stops it; and it dies with the server even when the server is
killed."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from live_http import serve_in_thread
from server_fixture import make_app
from test_webrtc_browser import _gaussians_ply

from server.streaming import StereoSettings
from server.streaming.stereo_client import StereoClient, StereoClientError, orbit_pose

ROOT = Path(__file__).resolve().parents[2]


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in state  # exited, not yet reaped by whoever inherited it


def _wait(cond: object, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.05)
    return False


class _Client:
    """A StereoClient running in a thread of its own until ``seconds`` or the peer closes."""

    def __init__(self, url: str, seconds: float = 120.0) -> None:
        self.client = StereoClient(url, "dev-operator", timeout_s=120)
        self.error: BaseException | None = None

        def run() -> None:
            try:
                asyncio.run(self.client.run(lambda i: orbit_pose(i, deg_per_pose=4.0), seconds, 20.0))
            except BaseException as exc:  # kept for the test to look at
                self.error = exc

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def frames(self, n: int, timeout_s: float = 150.0) -> bool:
        return _wait(lambda: len(self.client.frames) >= n or not self.thread.is_alive(), timeout_s) and (
            len(self.client.frames) >= n
        )


@pytest.mark.timeout(600)
def test_render_process_start_failure_kill_and_restart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    app, ctx = make_app(tmp_path)
    # the server's priority: this test is about the process's life, and at nice 19 (the default) a render
    # process on a busy 2-core host can take minutes to import (it failed so under a concurrent benchmark)
    app.state.stereo_settings = StereoSettings(eye_width=64, eye_height=48, render_nice=0)
    v = ctx.store.latest_version()
    assert v is not None
    ctx.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
    real_url = ctx.store.url  # type: ignore[attr-defined]
    try:
        with serve_in_thread(app, loop="asyncio") as url:
            # a render process that cannot open the store exits while starting: a typed 503, nothing held
            monkeypatch.setattr(ctx.store, "url", f"sqlite:///{tmp_path / 'missing' / 'x.db'}")
            c = _Client(url)
            c.thread.join(120)
            assert isinstance(c.error, StereoClientError), c.error
            assert "503" in str(c.error) and "stereo_unavailable" in str(c.error), c.error
            assert "exited while starting" in str(c.error)
            assert not app.state.stereo_sessions
            proc = app.state.stereo_process
            assert proc.starts == 1 and not proc.alive and proc.exit_codes and proc.exit_codes[0] != 0
            monkeypatch.setattr(ctx.store, "url", real_url)

            # the next offer starts it; both eyes come from the other process
            c = _Client(url)
            assert c.frames(2), (c.error, c.client.errors)
            assert app.state.stereo_process is proc
            assert proc.starts == 2 and proc.alive and proc.pid != os.getpid() and not _gone(proc.pid)
            (session,) = app.state.stereo_sessions
            assert session.frame_id >= 1  # the counter the render process reports

            # killed under a live session: the session ends, the server answers, the caps free up
            os.kill(proc.pid, 9)
            assert _wait(lambda: not app.state.stereo_sessions, 20), app.state.stereo_sessions
            assert session.closed and not proc.alive and proc.exit_codes[-1] == -9
            assert httpx.get(url + "/healthz", timeout=10).status_code == 200
            c.thread.join(60)  # the client sees its peer go
            assert not c.thread.is_alive()

            # the next offer starts a fresh render process
            old_pid = proc.pid
            c = _Client(url)
            assert c.frames(2), (c.error, c.client.errors)
            assert proc.starts == 3 and proc.alive and proc.pid != old_pid
            pid = proc.pid
        # the app's shutdown stopped it and ended the session
        assert _wait(lambda: _gone(pid), 15)
        assert not app.state.stereo_sessions and getattr(app.state, "stereo_process", None) is None
        c.thread.join(30)
        assert not c.thread.is_alive()
    finally:
        ctx.store.close()
    last = c.client.frames[-1]
    assert last.eyes[0].shape == (48, 64, 3) and last.eyes[0].std() > 3


KILLED_SERVER = """
import asyncio, os, sys
from server.streaming._render_proc import RenderProcess
from server.streaming import StereoSettings

async def main():
    rp = RenderProcess(sys.argv[1], "default", StereoSettings(), set())
    await rp._start()
    print(rp.pid, flush=True)
    os.kill(os.getpid(), 9)  # the server dies without stopping it

asyncio.run(main())
"""


@pytest.mark.timeout(300)
def test_render_process_dies_with_a_killed_server(tmp_path: Path) -> None:
    from scene_model import open_store

    open_store(f"sqlite:///{tmp_path / 's.db'}").close()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run(
        [sys.executable, "-c", KILLED_SERVER, f"sqlite:///{tmp_path / 's.db'}"],
        capture_output=True, text=True, timeout=240, env=env, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == -9, r.stderr[-2000:]
    pid = int(r.stdout.split()[0])
    assert _wait(lambda: _gone(pid), 15), f"render process {pid} outlived its server"


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="Linux scheduling policies")
def test_render_process_runs_below_the_server(tmp_path: Path) -> None:
    """``render_nice`` steps below the server, and under SCHED_IDLE with ``render_idle``."""
    from scene_model import open_store
    from server.streaming._render_proc import RenderProcess

    url = f"sqlite:///{tmp_path / 's.db'}"
    open_store(url).close()

    async def run(settings: StereoSettings) -> tuple[int, int]:
        rp = RenderProcess(url, "default", settings, set())
        await rp._start()
        assert rp.pid is not None
        try:
            return os.sched_getscheduler(rp.pid), os.getpriority(os.PRIO_PROCESS, rp.pid)
        finally:
            await rp.close()

    mine = os.getpriority(os.PRIO_PROCESS, 0)
    policy, nice = asyncio.run(run(StereoSettings(render_nice=3)))
    assert policy == os.SCHED_OTHER and nice == min(19, mine + 3)
    policy, nice = asyncio.run(run(StereoSettings(render_nice=0, render_idle=True)))
    assert policy == os.SCHED_IDLE and nice == mine


@pytest.mark.timeout(600)
def test_the_render_process_steps_aside_while_the_mapper_is_in_a_frame(tmp_path: Path) -> None:
    """With ``ingest_beacon``, the render process renders between the mapper's frames: while the beacon is
    lit its eyes advance one stage per ``beacon_max_wait_s`` at most (a stuck mapper slows them, never stops
    them); dark, they render at full rate."""
    from mapper import IngestBeacon

    beacon = IngestBeacon.create(tmp_path / "ingest.beacon")
    app, ctx = make_app(tmp_path)
    app.state.stereo_settings = StereoSettings(
        eye_width=64, eye_height=48, ingest_beacon=str(beacon.path), beacon_max_wait_s=0.3
    )
    v = ctx.store.latest_version()
    assert v is not None
    ctx.store.put_artifact(v, "gaussians", _gaussians_ply(), "application/x-ply")
    try:
        with serve_in_thread(app, loop="asyncio") as url:
            c = _Client(url)
            assert c.frames(3), c.error
            n0 = len(c.client.frames)
            time.sleep(3.0)
            dark = len(c.client.frames) - n0
            n1 = len(c.client.frames)
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:  # a mapper always in a frame (re-lit: never stale)
                with beacon.frame():
                    time.sleep(0.5)
            lit = len(c.client.frames) - n1
            assert dark >= 8 and lit <= 3, (dark, lit)
            assert c.frames(len(c.client.frames) + 3, 60)  # dark again: on it goes
    finally:
        beacon.close()
