"""``GET /v1/events``: server-sent event streams with bounded memory.

Each stream has a bounded queue (``ServerSettings.sse_queue_events``). A client that does not read
falls behind; when its queue is full it gets one final ``event: overflow`` carrying the last sequence
number it was sent, and the stream ends: it reconnects with ``?since=<last_seq>`` (the replay buffer,
bounded by bytes, fills the gap when it still holds it; when it no longer does the stream starts with
``event: gap``). The server's events are the store's (``DurableEventBus``): the sequence is global,
so a client may reconnect to any worker on the same store, or after a restart. One token holds at most
``max_sse_per_principal`` streams at once (429 ``too_many``).
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import AsyncIterator, Callable
from typing import Any

from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from tools import Event, ToolContext

from ._auth import Principal
from ._errors import TooManyError
from ._robot_feed import RobotPoseFeed
from ._sessions import SessionGuard
from ._settings import ServerSettings

KEEP_ALIVE_S = 15.0


class _EventStreamResponse(StreamingResponse):
    """A StreamingResponse that runs ``done`` once however it ends (even when the client left before
    the body started, so the generator's own ``finally`` never ran)."""

    def __init__(self, content: AsyncIterator[str], done: Callable[[], None], **kw: Any) -> None:
        super().__init__(content, **kw)
        self._done = done

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._done()


def _frame(e: Event) -> str:
    if e.type == "robot":  # a pose sample (server._robot_feed): no id, Last-Event-ID stays put
        return f"event: robot\ndata: {e.model_dump_json()}\n\n"
    return f"id: {e.seq}\nevent: {e.type}\ndata: {e.model_dump_json()}\n\n"


class EventStreams:
    def __init__(
        self,
        ctx: ToolContext,
        sessions: SessionGuard,
        settings: ServerSettings,
        robot_feed: RobotPoseFeed | None = None,
    ) -> None:
        self.ctx = ctx
        self.robot_feed = robot_feed
        self.sessions = sessions
        self.settings = settings
        self._lock = threading.Lock()
        self._open: dict[str, int] = {}

    def open_count(self, principal: Principal) -> int:
        with self._lock:
            return self._open.get(principal.id, 0)

    def _acquire(self, principal: Principal) -> None:
        with self._lock:
            n = self._open.get(principal.id, 0)
            if n >= self.settings.max_sse_per_principal:
                raise TooManyError(
                    f"this token already has {n} event streams open (the limit); close one first",
                    field="events",
                )
            self._open[principal.id] = n + 1

    def _release(self, principal: Principal) -> None:
        with self._lock:
            n = self._open.get(principal.id, 1) - 1
            if n <= 0:
                self._open.pop(principal.id, None)
            else:
                self._open[principal.id] = n

    def open(
        self, principal: Principal, session_id: str | None, since: int, limit: int | None, robot: bool = False
    ) -> StreamingResponse:
        """``robot``: also the robot's pose samples (``server._robot_feed``; off by default, so that a
        script counting events with ``limit`` is not flooded by them)."""
        self._acquire(principal)
        try:
            return self._stream(principal, session_id, since, limit, robot)
        except BaseException:
            self._release(principal)
            raise

    def _stream(
        self, principal: Principal, session_id: str | None, since: int, limit: int | None, robot: bool
    ) -> StreamingResponse:
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[Event | None] = asyncio.Queue(maxsize=self.settings.sse_queue_events)
        overflowed = False

        scene_id = self.ctx.config.scene_id

        def wanted(e: Event) -> bool:
            if not e.concerns_scene(scene_id):
                return False  # another scene of the store (another server serves it)
            if session_id is not None and e.session_id is not None and e.session_id != session_id:
                return False
            return self.sessions.may_see(principal, e.session_id)

        def put(e: Event) -> None:  # on the loop
            nonlocal overflowed
            if overflowed:
                return
            try:
                queue.put_nowait(e)
            except asyncio.QueueFull:
                overflowed = True
                # make room for the end marker: the client resyncs from the last event it got
                with_room = queue.get_nowait()
                del with_room
                queue.put_nowait(None)

        def push(e: Event) -> None:  # on the publishing thread
            if wanted(e):
                loop.call_soon_threadsafe(put, e)

        handle = self.ctx.events.subscribe(push)
        feed = self.robot_feed if robot else None

        def push_sample(e: Event) -> None:  # on the server's tick thread
            loop.call_soon_threadsafe(put, e)

        feed_handle = feed.subscribe(push_sample) if feed is not None else None
        backlog = [e for e in self.ctx.events.since(since) if wanted(e)] if since else []
        oldest = self.ctx.events.oldest_seq() if since else None
        # events after ``since`` were pruned (retention): say so, the client resyncs its state
        gap = oldest is not None and since < oldest - 1
        closed = False

        def done() -> None:
            nonlocal closed
            if not closed:
                closed = True
                self.ctx.events.unsubscribe(handle)
                if feed is not None and feed_handle is not None:
                    feed.unsubscribe(feed_handle)
                self._release(principal)

        async def stream() -> AsyncIterator[str]:
            sent = 0
            last = since
            try:
                yield ": connected\n\n"
                if gap:
                    data = {
                        "since": since,
                        "oldest_seq": oldest,
                        "reason": "events after since are no longer kept; reload the state you follow",
                    }
                    yield f"event: gap\ndata: {json.dumps(data)}\n\n"
                for e in backlog:
                    last = e.seq
                    yield _frame(e)
                    sent += 1
                    if limit is not None and sent >= limit:
                        return
                while True:
                    try:
                        item = await asyncio.wait_for(queue.get(), timeout=KEEP_ALIVE_S)
                    except TimeoutError:
                        yield ": keep-alive\n\n"
                        continue
                    if item is None:
                        data = {
                            "last_seq": last,
                            "reason": "the client fell behind; reconnect with ?since=last_seq",
                        }
                        yield f"event: overflow\ndata: {json.dumps(data)}\n\n"
                        return
                    if item.type == "robot":
                        yield _frame(item)
                    elif item.seq <= last:
                        continue
                    else:
                        last = item.seq
                        yield _frame(item)
                    sent += 1
                    if limit is not None and sent >= limit:
                        return
            finally:
                done()

        return _EventStreamResponse(
            stream(), done, media_type="text/event-stream", headers={"Cache-Control": "no-cache"}
        )
