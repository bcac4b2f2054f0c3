"""Live MCP state per client connection: resource subscriptions, the log level, log forwarding.

One ``LiveHub`` per server. It listens to the tools' event bus for ``scene_version`` events (the
store's version feed: ``ToolContext.poll_scene`` is the one reader of the store's newest version, run
by the server's feed loop, never per client; woken at once by a publish in this process through
``scene_model.watch_publishes``, else every ``version_feed_s``). ``latest`` is announced as soon as
the version is known (it needs nothing else); then the new version is diffed against the previous one
once and ``notifications/resources/updated`` goes to every connection subscribed to an affected URI
(``quality`` when an object's quality changed; ``objects/{id}`` when that object's state changed or it
took part in a merge or split). ``notifications/resources/list_changed`` goes to every
connection when the scene first appears or its set of objects changes. The same events are published
on the SDK's subscription bus, so 2026-07-28 clients (``subscriptions/listen``) get them too.

``logging/setLevel`` sets a connection's level; from then on the server's own log records (the
``cogreal`` loggers) at or above it are sent as ``notifications/message``: records raised while serving
that connection's requests, and server-wide ones (new versions, the feed). Each connection has a token
bucket (``log_rate`` per second, ``log_burst``); what it drops is counted and reported in the next
message that gets through."""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import logging
import math
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from mcp.server.connection import Connection
from mcp.server.context import ServerRequestContext
from mcp.server.subscriptions import ResourcesListChanged, ResourceUpdated, SubscriptionBus

from scene_model import ObjectStatus, SceneModel, unwatch_publishes, watch_publishes
from tools import Event, ToolContext

from ._mcp_resources import latest_uri, object_uri, quality_uri

LEVELS = ("debug", "info", "notice", "warning", "error", "critical", "alert", "emergency")
_PY_LEVEL = {"debug": 10, "info": 20, "notice": 25, "warning": 30, "error": 40, "critical": 50}
log = logging.getLogger("cogreal.mcp")

# the connection whose request is being served (tags log records raised while serving it)
current_peer: contextvars.ContextVar[int | None] = contextvars.ContextVar("cogreal_mcp_peer", default=None)


def connection_of(ctx: ServerRequestContext[Any, Any]) -> Connection:
    """The ``Connection`` behind a request (the SDK keeps it on the per-request session)."""
    conn: Connection = ctx.session._connection
    return conn


def mcp_level(levelno: int) -> str:
    if levelno >= 50:
        return "critical"
    if levelno >= 40:
        return "error"
    if levelno >= 30:
        return "warning"
    if levelno >= 25:
        return "notice"
    if levelno >= 20:
        return "info"
    return "debug"


@dataclass
class Peer:
    """One client connection."""

    key: int
    connection: Connection
    uris: set[str] = field(default_factory=set)
    log_level: str | None = None
    tokens: float = 0.0
    refilled: float = field(default_factory=time.monotonic)
    dropped: int = 0

    @property
    def log_levelno(self) -> int:
        return math.inf if self.log_level is None else _PY_LEVEL.get(self.log_level, 50)  # type: ignore[return-value]


@dataclass(frozen=True)
class VersionChange:
    version: int
    previous: int | None
    changed_ids: frozenset[int]
    quality_changed: bool
    list_changed: bool


def diff_versions(old: SceneModel | None, new: SceneModel) -> VersionChange:
    """What changed from ``old`` to ``new`` (every object when ``old`` is unknown)."""
    new_by = {o.id: o for o in new.objects}
    if old is None:
        return VersionChange(new.version, None, frozenset(new_by), True, True)
    old_by = {o.id: o for o in old.objects}
    # objects are immutable and the store hands out one instance per stored row (its row cache, and
    # the incremental snapshot keeps unchanged objects), so `is` settles nearly all of them; `==` only
    # runs for the rest (a snapshot read by another path is still diffed correctly, just slower)
    changed = set()
    for i in new_by.keys() | old_by.keys():
        a, b = new_by.get(i), old_by.get(i)
        if a is not b and a != b:
            changed.add(i)
    for m in new.merges:
        if m.version > old.version:
            changed.update((m.absorbed_id, m.survivor_id))
    for s in new.splits:
        if s.version > old.version:
            changed.update((s.source_id, *s.result_ids))
    quality = any(
        (new_by[i].quality if i in new_by else None) != (old_by[i].quality if i in old_by else None)
        or (new_by[i].status if i in new_by else None) != (old_by[i].status if i in old_by else None)
        for i in changed
    )

    def active(by: dict[int, Any]) -> set[int]:
        return {i for i, o in by.items() if o.status is ObjectStatus.ACTIVE}

    return VersionChange(
        new.version, old.version, frozenset(changed), quality, active(new_by) != active(old_by)
    )


class LiveHub:
    def __init__(
        self,
        ctx: ToolContext,
        bus: SubscriptionBus | None = None,
        *,
        log_rate: float = 20.0,
        log_burst: int = 40,
    ) -> None:
        self.ctx = ctx
        self.bus = bus
        self.log_rate = log_rate
        self.log_burst = log_burst
        self.peers: dict[int, Peer] = {}
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[int] | None = None
        self._last: SceneModel | None = None
        self._announced: int | None = None  # the newest version whose `latest` update went out
        self._handler = _ForwardHandler(self)
        self.sent_updates = 0

    # -- connections ---------------------------------------------------------------------------
    def peer(self, connection: Connection) -> Peer:
        """The ``Peer`` of a connection (registered on first sight; dropped when it closes)."""
        key = id(connection)
        with self._lock:
            p = self.peers.get(key)
            if p is not None and p.connection is connection:
                return p
            p = self.peers[key] = Peer(key, connection, tokens=float(self.log_burst))
        connection.exit_stack.callback(self._drop, key, connection)
        return p

    def _drop(self, key: int, connection: Connection) -> None:
        with self._lock:
            p = self.peers.get(key)
            if p is not None and p.connection is connection:
                del self.peers[key]

    def subscribe(self, peer: Peer, uri: str) -> None:
        with self._lock:
            peer.uris.add(uri)
        log.info("subscribed to %s", uri)

    def unsubscribe(self, peer: Peer, uri: str) -> bool:
        with self._lock:
            had = uri in peer.uris
            peer.uris.discard(uri)
        return had

    def set_level(self, peer: Peer, level: str) -> None:
        with self._lock:
            peer.log_level = level
        root = logging.getLogger("cogreal")
        if root.getEffectiveLevel() > peer.log_levelno:
            root.setLevel(peer.log_levelno)  # debug records are only made once someone asks for them
        log.info("log level set to %s", level)

    # -- the version feed ------------------------------------------------------------------------
    async def run(self, feed_s: float) -> None:
        """The version feed: read the store's newest version (one reader for all clients) when a
        publish in this process says so (``scene_model.watch_publishes``), else every ``feed_s``
        (a writer in another process), and fan out."""
        self._loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue()
        queue = self._queue
        wake = asyncio.Event()
        loop = self._loop
        sid = self.ctx.config.scene_id

        def on_publish(_url: str, scene_id: str, _version: int) -> None:
            if scene_id == sid and not loop.is_closed():
                loop.call_soon_threadsafe(wake.set)

        handle = self.ctx.events.subscribe(self._on_event)
        watch = watch_publishes(on_publish)
        root = logging.getLogger("cogreal")
        root.addHandler(self._handler)
        # the server's own records go to the MCP sessions that asked; the console keeps warnings only
        console = logging.StreamHandler()
        console.setLevel(logging.WARNING)
        root.addHandler(console)
        propagate, root.propagate = root.propagate, False
        if root.level == logging.NOTSET:
            root.setLevel(logging.INFO)
        try:
            latest = await asyncio.to_thread(self.ctx.store.latest_version, sid)
            if latest is not None:
                self._last = await asyncio.to_thread(self.ctx.store.at_version, latest, sid)
                self._announced = latest

            async def poll() -> None:
                while True:
                    wake.clear()
                    await asyncio.to_thread(self.ctx.poll_scene)
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(wake.wait(), feed_s)

            poller = asyncio.create_task(poll())
            try:
                while True:
                    version = await queue.get()
                    try:
                        await self._publish(version)
                    except Exception:  # the feed must outlive one bad version
                        log.exception("resource notifications for version %d failed", version)
            finally:
                poller.cancel()
        finally:
            unwatch_publishes(watch)
            self.ctx.events.unsubscribe(handle)
            root.removeHandler(self._handler)
            root.removeHandler(console)
            root.propagate = propagate

    def _on_event(self, event: Event) -> None:
        if event.type != "scene_version" or self._loop is None or self._queue is None:
            return
        if not event.concerns_scene(self.ctx.config.scene_id):
            return  # another scene's version (every scene of the store shares the event log)
        version = event.data.get("version")
        if isinstance(version, int):
            self._loop.call_soon_threadsafe(self._queue.put_nowait, version)

    async def _publish(self, version: int) -> None:
        """``latest`` first (it needs only the version number), then the diff's URIs."""
        if self._announced is not None and version <= self._announced:
            return
        self._announced = version
        sid = self.ctx.config.scene_id
        await self.notify_uris({latest_uri(sid)}, list_changed=False)
        t0 = time.perf_counter()
        new = await asyncio.to_thread(self.ctx.store.at_version, version, sid)
        change = diff_versions(self._last, new)
        self._last = new
        await self.notify_change(change, skip={latest_uri(sid)})
        log.info(
            "scene %s version %d published (%d objects changed; diff sent after %.1f ms)",
            sid, version, len(change.changed_ids), (time.perf_counter() - t0) * 1000,
        )  # fmt: skip

    def affected(self, change: VersionChange) -> set[str]:
        sid = self.ctx.config.scene_id
        uris = {latest_uri(sid)}
        if change.quality_changed:
            uris.add(quality_uri(sid))
        uris.update(object_uri(sid, i) for i in change.changed_ids)
        return uris

    async def notify_change(
        self, change: VersionChange, skip: frozenset[str] | set[str] = frozenset()
    ) -> None:
        """``resources/updated`` for what ``change`` affected (less ``skip``, already sent), and
        ``list_changed`` when the set of active objects changed."""
        await self.notify_uris(self.affected(change) - set(skip), list_changed=change.list_changed)

    async def notify_uris(self, uris: set[str], *, list_changed: bool) -> None:
        with self._lock:
            targets = [(p.connection, sorted(p.uris & uris)) for p in self.peers.values()]
        sends = []
        for conn, wanted in targets:
            if list_changed:
                sends.append(conn.send_resource_list_changed())
            sends.extend(conn.send_resource_updated(u) for u in wanted)
            self.sent_updates += len(wanted)
        if sends:
            await asyncio.gather(*sends, return_exceptions=True)
        if self.bus is not None:
            if list_changed:
                await self.bus.publish(ResourcesListChanged())
            for u in sorted(uris):
                await self.bus.publish(ResourceUpdated(uri=u))

    # -- logging -------------------------------------------------------------------------------------
    def forward(self, record: logging.LogRecord) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        origin = getattr(record, "mcp_peer", None)
        now = time.monotonic()
        out: list[tuple[Connection, dict[str, Any]]] = []
        with self._lock:
            for p in self.peers.values():
                if record.levelno < p.log_levelno or (origin is not None and origin != p.key):
                    continue
                p.tokens = min(float(self.log_burst), p.tokens + (now - p.refilled) * self.log_rate)
                p.refilled = now
                if p.tokens < 1.0:
                    p.dropped += 1
                    continue
                p.tokens -= 1.0
                data: dict[str, Any] = {"message": record.getMessage()}
                if p.dropped:
                    data["dropped_before"] = p.dropped
                    p.dropped = 0
                params = {"level": mcp_level(record.levelno), "logger": record.name, "data": data}
                out.append((p.connection, params))
        for conn, params in out:
            asyncio.run_coroutine_threadsafe(_notify(conn, params), loop)


async def _notify(conn: Connection, params: dict[str, Any]) -> None:
    await conn.notify("notifications/message", params)


class _ForwardHandler(logging.Handler):
    def __init__(self, hub: LiveHub) -> None:
        super().__init__(logging.DEBUG)
        self.hub = hub

    def emit(self, record: logging.LogRecord) -> None:
        if not hasattr(record, "mcp_peer"):
            record.mcp_peer = current_peer.get()
        try:
            self.hub.forward(record)
        except Exception:  # a log handler never raises into the code that logs
            self.handleError(record)


def levels_at_or_above(level: str) -> Iterable[str]:
    return LEVELS[LEVELS.index(level) :]
