"""The server's side of the remote-stereo render process (``_render_main``): it starts the process on
the first offer (a server nobody asks for stereo never pays for torch and aiortc), hands it each admitted
offer and each session's overlays, and stops it with the app (``close``; the process also exits on its
own when the server's end of its stdin closes, i.e. when the server dies).

Authentication, roles, Host / Origin, the body limit and the session caps stay in the route
(``_webrtc``): the render process only ever sees offers the server admitted. A render process that dies
ends its sessions (``stereo_sessions`` forgets them, so the caps free up), an offer waiting on it gets
``StereoUnavailableError`` (503), and the next offer starts a fresh one.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .._errors import BadRequestError
from ._overlays import Overlays
from ._render_proto import (
    FROM_RENDER,
    Answer,
    Close,
    Closed,
    Frames,
    Hello,
    Open,
    Quality,
    Ready,
    Refused,
    SetOverlays,
    line,
)
from ._webrtc_models import StereoSettings, StereoUnavailableError
from ._workers import run_for_clients

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]  # the directory that holds the ``server`` package
STOP_S = 5.0  # how long a render process may take to close its sessions before it is killed


class RemoteSession:
    """The server's handle on a session that lives in the render process: what the caps count
    (``principal``), the frame counter the render process reports, and the overlay feed."""

    def __init__(self, proc: RenderProcess, sid: int, principal: str) -> None:
        self.proc, self.sid, self.principal = proc, sid, principal
        self.frame_id = 0
        self.skipped = 0
        self.quality = False  # what the page asks for; the overlays are gathered with it
        self.closed = False
        self._feed: asyncio.Task[None] | None = None

    def feed(self, gather: Callable[[bool], Overlays], period_s: float) -> None:
        async def run() -> None:
            last: Overlays | None = None
            failed = False
            while not self.closed:
                try:
                    ov = await run_for_clients(gather, self.quality)
                except Exception as exc:  # the eyes keep the last overlays; logged once
                    if not failed:
                        log.warning("remote stereo: overlays of session %s failed: %s", self.sid, exc)
                    failed = True
                else:
                    failed = False
                    if ov != last:
                        self.proc.send(SetOverlays(sid=self.sid, overlays=ov))
                        last = ov
                await asyncio.sleep(period_s)

        self._feed = asyncio.create_task(run())

    def ended(self) -> None:
        self.closed = True
        if self._feed is not None and self._feed is not asyncio.current_task():
            self._feed.cancel()

    async def close(self) -> None:
        if self.closed:
            return
        self.ended()
        self.proc.forget(self)
        self.proc.send(Close(sid=self.sid))


class RenderProcess:
    """One render process for the app's sessions (started on demand, restarted after it died)."""

    def __init__(self, db_url: str, scene_id: str, settings: StereoSettings, sessions: set[Any]) -> None:
        self.db_url, self.scene_id, self.settings, self.sessions = db_url, scene_id, settings, sessions
        self.pid: int | None = None
        self.device: str | None = None
        self.starts = 0
        self.exit_codes: list[int] = []
        self._proc: asyncio.subprocess.Process | None = None
        self._reader: asyncio.Task[None] | None = None
        self._pending: dict[int, asyncio.Future[Answer | Refused]] = {}
        self._remote: dict[int, RemoteSession] = {}
        self._sid = 0
        self._lock = asyncio.Lock()

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.returncode is None

    async def _start(self) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "server.streaming._render_main",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env, cwd=str(ROOT),
        )  # fmt: skip
        assert proc.stdin is not None and proc.stdout is not None
        self.starts += 1
        proc.stdin.write(line(Hello(db_url=self.db_url, scene_id=self.scene_id, settings=self.settings)))
        try:
            first = await asyncio.wait_for(proc.stdout.readline(), self.settings.start_timeout_s)
        except TimeoutError:
            proc.kill()
            await proc.wait()
            raise StereoUnavailableError(
                f"the render process did not start within {self.settings.start_timeout_s:g} s"
            ) from None
        try:
            ready = FROM_RENDER.validate_json(first) if first else None
        except ValidationError:
            ready = None
        if not isinstance(ready, Ready):
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            rc = await proc.wait()
            self.exit_codes.append(rc)
            raise StereoUnavailableError(
                f"the render process exited while starting (exit code {rc}; its error is in the server's log)"
            )
        self._proc, self.pid, self.device = proc, ready.pid, ready.device
        self._reader = asyncio.create_task(self._read(proc))

    async def _read(self, proc: asyncio.subprocess.Process) -> None:
        assert proc.stdout is not None
        broken = True
        try:
            while raw := await proc.stdout.readline():
                self._dispatch(raw)
            broken = False  # end of its output: it is exiting
        finally:
            if broken and proc.returncode is None:  # the stream broke (a line too long), not the process
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
            try:
                rc = await asyncio.wait_for(proc.wait(), STOP_S)
            except TimeoutError:  # its output closed but it does not exit
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                rc = await proc.wait()
            self._died(proc, rc)

    def _dispatch(self, raw: bytes) -> None:
        try:
            msg = FROM_RENDER.validate_json(raw)
        except ValidationError as exc:
            log.warning("remote stereo: a bad message from the render process: %s", exc)
            return
        if isinstance(msg, Answer | Refused):
            fut = self._pending.get(msg.sid)
            if fut is not None and not fut.done():
                fut.set_result(msg)
            return
        if isinstance(msg, Ready):  # only the first line of a process says it
            return
        s = self._remote.get(msg.sid)
        if s is None:
            return
        if isinstance(msg, Frames):
            s.frame_id, s.skipped = msg.frame_id, msg.skipped
        elif isinstance(msg, Quality):
            s.quality = msg.on
        elif isinstance(msg, Closed):
            self.forget(s)
            s.ended()

    def _died(self, proc: asyncio.subprocess.Process, rc: int) -> None:
        if self._proc is not proc:
            return
        self._proc = None
        self.exit_codes.append(rc)
        log.warning("remote stereo: the render process exited (code %s); its sessions ended", rc)
        for fut in self._pending.values():
            if not fut.done():
                fut.set_exception(StereoUnavailableError(f"the render process exited (code {rc})"))
        for s in list(self._remote.values()):
            self.forget(s)
            s.ended()

    def forget(self, s: RemoteSession) -> None:
        self._remote.pop(s.sid, None)
        self.sessions.discard(s)

    def send(self, msg: Open | SetOverlays | Close) -> bool:
        proc = self._proc
        if proc is None or proc.returncode is not None or proc.stdin is None or proc.stdin.is_closing():
            return False
        proc.stdin.write(line(msg))
        return True

    async def open(
        self, sdp: str, principal: str, gather: Callable[[bool], Overlays]
    ) -> tuple[RemoteSession, str]:
        """A session for an admitted offer and the answer's SDP, from the render process (started first if
        it is not running). ``gather(quality)`` gives the session's overlays (called on a worker thread)."""
        async with self._lock:
            if self._proc is not None and self._proc.returncode is not None and self._reader is not None:
                await self._reader  # a process that died and is not yet reaped: its sessions end first
            if self._proc is None:
                await self._start()
        self._sid += 1
        session = RemoteSession(self, self._sid, principal)
        self._remote[session.sid] = session
        self.sessions.add(session)
        fut: asyncio.Future[Answer | Refused] = asyncio.get_running_loop().create_future()
        self._pending[session.sid] = fut
        try:
            if not self.send(Open(sid=session.sid, sdp=sdp)):
                raise StereoUnavailableError("the render process exited")
            got = await asyncio.wait_for(fut, self.settings.connect_timeout_s)
        except TimeoutError:
            await session.close()
            raise StereoUnavailableError("the render process did not answer the offer in time") from None
        except BaseException:
            await session.close()
            raise
        finally:
            self._pending.pop(session.sid, None)
        if isinstance(got, Refused):
            await session.close()
            if got.field is not None:
                raise BadRequestError(got.message, field=got.field)
            raise StereoUnavailableError(got.message)
        session.feed(gather, self.settings.overlay_period_s)
        return session, got.sdp

    async def close(self) -> None:
        """Stop the render process (its sessions end): end of its stdin, then a kill after ``STOP_S``."""
        proc, self._proc = self._proc, None
        for s in list(self._remote.values()):
            self.forget(s)
            s.ended()
        if proc is None:
            return
        if proc.stdin is not None:
            proc.stdin.close()
        try:
            await asyncio.wait_for(proc.wait(), STOP_S)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
        if proc.returncode is not None:
            self.exit_codes.append(proc.returncode)
        if self._reader is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
