"""The remote-stereo session behind ``POST /v1/webrtc/offer`` (aiortc on the host): its data channels,
the newest-pose render loop and the chunked JPEG frames (layouts in ``_webrtc``)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from typing import Any

from aiortc import RTCConfiguration, RTCIceServer, RTCPeerConnection, RTCSessionDescription
from pydantic import ValidationError

from .._errors import BadRequestError
from ._overlays import Overlays
from ._stereo import PoseMessage, StereoRenderer
from ._webrtc_models import CHUNK, MAX_MESSAGE, StereoSettings
from ._workers import run_for_clients


class StereoSession:
    def __init__(
        self,
        pc: RTCPeerConnection,
        renderer: StereoRenderer,
        settings: StereoSettings,
        who: str,
        overlays: Callable[[PoseMessage], Overlays | None] | None = None,
    ) -> None:
        self.pc, self.renderer, self.settings, self.principal = pc, renderer, settings, who
        self.overlays = overlays
        self.ctl: Any = None
        self.frames: Any = None
        self.pose: PoseMessage | None = None
        self.frame_id = 0
        self.skipped = 0
        self._last = 0.0  # when the last frame started (monotonic s)
        self._wake = asyncio.Event()
        self.task = asyncio.create_task(self._run())
        self.expiry: asyncio.Task[None] | None = None
        self.closed = False

    def on_ctl(self, message: object) -> None:
        if not isinstance(message, str) or len(message) > MAX_MESSAGE:
            self._error("ctl messages are JSON text of at most 64 KiB")
            return
        try:
            self.pose = PoseMessage.model_validate_json(message)  # the newest replaces any waiting one
        except ValidationError as exc:
            e = exc.errors()[0]
            self._error(f"{'.'.join(map(str, e['loc']))}: {e['msg']}")
            return
        self._wake.set()

    def _error(self, message: str) -> None:
        if self.ctl is not None and self.ctl.readyState == "open":
            self.ctl.send(json.dumps({"type": "error", "message": message[:300]}))

    async def _run(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            pose, ch = self.pose, self.frames
            if pose is None or ch is None or ch.readyState != "open":
                continue
            if ch.bufferedAmount > self.settings.max_buffered:
                self.skipped += 1
                await asyncio.sleep(0.005)
                self._wake.set()
                continue
            if self.settings.max_fps is not None:  # the cap: wait out the rest of the frame interval
                wait = self._last + 1.0 / self.settings.max_fps - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                    pose, ch = self.pose, self.frames  # the newest pose after the wait
                    if pose is None or ch is None or ch.readyState != "open":
                        continue
            self._last = time.monotonic()
            self.frame_id += 1
            sent, ms = 0, 0.0
            ov = None if self.overlays is None else await run_for_clients(self.overlays, pose)
            for eye, e in enumerate(pose.eyes):
                render = self.renderer.render
                jpeg, render_ms = await asyncio.get_running_loop().run_in_executor(
                    self.renderer.executor, render, e, ov
                )
                ms += render_ms
                step = MAX_MESSAGE - CHUNK.size
                parts = [jpeg[i : i + step] for i in range(0, len(jpeg), step)]
                await self.renderer.dark()  # SCTP + DTLS of the chunks between the mapper's frames
                for k, part in enumerate(parts):
                    ch.send(CHUNK.pack(self.frame_id, pose.id, eye, k, len(parts), 0) + part)
                sent += len(jpeg)
            if self.ctl is not None and self.ctl.readyState == "open":
                self.ctl.send(json.dumps({"type": "frame", "frame": self.frame_id, "pose": pose.id,
                                          "render_ms": ms, "bytes": sent}))  # fmt: skip

    async def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        current = asyncio.current_task()
        for t in (self.task, self.expiry):
            if t is not None and t is not current:
                t.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await t
        await self.pc.close()


async def open_session(
    offer_sdp: str,
    renderer: StereoRenderer,
    settings: StereoSettings,
    who: str,
    sessions: set[StereoSession],
    overlays: Callable[[PoseMessage], Overlays | None] | None = None,
) -> tuple[StereoSession, str]:
    """A session for ``offer_sdp`` and the answer's SDP (every ICE candidate in it: non-trickle)."""
    pc = RTCPeerConnection(RTCConfiguration(iceServers=[RTCIceServer(urls=u) for u in settings.ice_servers]))
    session = StereoSession(pc, renderer, settings, who, overlays)
    sessions.add(session)

    @pc.on("datachannel")
    def _channel(ch: Any) -> None:
        if ch.label == "ctl":
            session.ctl = ch
            ch.on("message", session.on_ctl)
        elif ch.label == "frames":
            session.frames = ch

    @pc.on("connectionstatechange")
    async def _state() -> None:
        if pc.connectionState in ("failed", "closed"):
            sessions.discard(session)
            await session.close()

    try:
        await pc.setRemoteDescription(RTCSessionDescription(sdp=offer_sdp, type="offer"))
        await pc.setLocalDescription(await pc.createAnswer())
    except (ValueError, AttributeError, KeyError, IndexError) as exc:  # aiortc on an SDP it cannot use
        sessions.discard(session)
        await session.close()
        raise BadRequestError(f"the SDP offer was refused: {str(exc)[:200]}", field="sdp") from exc

    async def _expire() -> None:
        await asyncio.sleep(settings.connect_timeout_s)
        if pc.connectionState != "connected":
            sessions.discard(session)
            await session.close()

    session.expiry = asyncio.create_task(_expire())
    return session, pc.localDescription.sdp
