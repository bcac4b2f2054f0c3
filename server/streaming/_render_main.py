"""The remote-stereo render process: ``python -m server.streaming._render_main``, started by the server
(``_render_proc.RenderProcess``), never by hand. It holds the sessions' aiortc peer connections and renders
their eyes (``_rtc``, ``_stereo``) in a process of its own, so that none of that Python (aiortc's SCTP and
DTLS, the renderer's glue, the JPEG chunks) runs under the server's GIL, which a mapper in the server's
process needs. It reads the map from the store as any other reader does (``hello.db_url``) and gets each
session's overlays from the server (the tool state is the server's). The whole process runs
``render_nice`` steps below the server. It exits when its stdin ends (the server closed it or died) and,
on Linux, when the thread that started it ends (``PR_SET_PDEATHSIG``). Messages: ``_render_proto``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import sys
import threading
from typing import IO, Any

from pydantic import ValidationError

from .._errors import BadRequestError
from ._overlays import Overlays
from ._render_proto import (
    TO_RENDER,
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

REPORT_S = 0.25  # how often frame counters and ended sessions go to the server


def _die_with_parent() -> None:
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() == 1:  # the server died before the line above
        os._exit(0)


class _Out:
    """The protocol's side of stdout (a private copy of fd 1; fd 1 itself goes to stderr, so a library
    that prints cannot corrupt the stream), written from the loop and from render threads."""

    def __init__(self) -> None:
        self._f: IO[bytes] = os.fdopen(os.dup(1), "wb", buffering=0)
        os.dup2(2, 1)
        sys.stdout = sys.stderr
        self._lock = threading.Lock()

    def send(self, msg: Any) -> None:
        with self._lock, contextlib.suppress(BrokenPipeError):
            self._f.write(line(msg))


async def _serve(out: _Out) -> None:
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader(limit=1 << 20)
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    first = await reader.readline()
    if not first:
        return
    hello = TO_RENDER.validate_json(first)
    if not isinstance(hello, Hello):
        raise SystemExit("the first message must be hello")
    settings = hello.settings
    if settings.render_nice and hasattr(os, "nice"):
        os.nice(settings.render_nice)  # threads started from here on inherit it
    if settings.render_idle and hasattr(os, "SCHED_IDLE"):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # inherited by later threads too
    from scene_model import open_store

    from ._rtc import StereoSession, open_session
    from ._stereo import PoseMessage, StereoRenderer, beacon_link

    store = open_store(hello.db_url)
    renderer = StereoRenderer(
        store, hello.scene_id, settings.eye_width, settings.eye_height, settings.jpeg_quality, 0,
        beacon_link(settings), settings.mesh_cell_m,
    )  # fmt: skip
    sessions: set[StereoSession] = set()
    by_sid: dict[int, StereoSession] = {}
    overlays: dict[int, Overlays] = {}
    quality: dict[int, bool] = {}
    reported: dict[int, int] = {}
    dropped: set[int] = set()  # closed by the server while still opening (it gave up waiting)
    out.send(Ready(pid=os.getpid(), device=renderer.device))

    async def report() -> None:
        while True:
            await asyncio.sleep(REPORT_S)
            for sid, s in list(by_sid.items()):
                if s.closed or s not in sessions:
                    del by_sid[sid]
                    overlays.pop(sid, None)
                    await s.close()
                    out.send(Closed(sid=sid))
                elif reported.get(sid) != s.frame_id:
                    reported[sid] = s.frame_id
                    out.send(Frames(sid=sid, frame_id=s.frame_id, skipped=s.skipped))

    async def open_(msg: Open) -> None:
        sid = msg.sid

        def ov(pose: PoseMessage) -> Overlays | None:  # on a worker thread, once per frame
            if quality.get(sid, False) != pose.quality:
                quality[sid] = pose.quality
                out.send(Quality(sid=sid, on=pose.quality))
            return overlays.get(sid)

        try:
            s, sdp = await open_session(msg.sdp, renderer, settings, str(sid), sessions, ov)
        except BadRequestError as exc:
            out.send(Refused(sid=sid, message=exc.reason, field=exc.field))
            return
        except Exception as exc:  # any failure here is this offer's, reported to the server
            out.send(
                Refused(sid=sid, message=f"the render process failed: {type(exc).__name__}: {exc}"[:300])
            )
            return
        if sid in dropped:
            dropped.discard(sid)
            sessions.discard(s)
            await s.close()
            return
        by_sid[sid] = s
        out.send(Answer(sid=sid, sdp=sdp))

    reporter = asyncio.create_task(report())
    opening: set[asyncio.Task[None]] = set()
    try:
        while raw := await reader.readline():
            try:
                msg = TO_RENDER.validate_json(raw)
            except ValidationError as exc:
                print(f"render process: a bad message from the server: {exc}", file=sys.stderr)
                continue
            if isinstance(msg, Open):
                t = asyncio.create_task(open_(msg))
                opening.add(t)
                t.add_done_callback(opening.discard)
            elif isinstance(msg, SetOverlays):
                overlays[msg.sid] = msg.overlays
            elif isinstance(msg, Close):
                s = by_sid.pop(msg.sid, None)
                overlays.pop(msg.sid, None)
                if s is not None:
                    sessions.discard(s)
                    await s.close()
                elif any(not t.done() for t in opening):
                    dropped.add(msg.sid)
    finally:  # the server closed the pipe (or died): close everything and go
        reporter.cancel()
        for t in (reporter, *opening):
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
        for s in list(sessions | set(by_sid.values())):
            await s.close()
        renderer.close()
        store.close()


def main() -> int:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C of the server's terminal: the server stops us
    out = _Out()
    asyncio.run(_serve(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
