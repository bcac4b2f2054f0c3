"""The MCP version feed (server/_mcp_live.py) on a real SQLite store, with recording connections: a
publish in this process wakes the feed at once (no poll interval in the path), and ``latest`` is
announced before the new version is read and diffed (a slow read delays only the per-object URIs)."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from pathlib import Path
from typing import Any

from scene_fixture import FAST, publish, scene

from scene_model import open_store
from server._mcp_live import LiveHub
from tools import ToolContext

LATEST = "cogreal://scenes/default/latest"
OBJ9 = "cogreal://scenes/default/objects/9"


class Conn:
    """What ``LiveHub`` needs of an SDK ``Connection``: the two sends, and an exit stack."""

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.exit_stack = contextlib.ExitStack()

    async def send_resource_updated(self, uri: str) -> None:
        self.sent.append(uri)

    async def send_resource_list_changed(self) -> None:
        self.sent.append("list_changed")


async def _until(pred: Any, what: str, timeout: float = 60.0) -> None:
    end = asyncio.get_running_loop().time() + timeout
    while not pred():
        assert asyncio.get_running_loop().time() < end, f"never: {what}"
        await asyncio.sleep(0.01)


def _hub(tmp_path: Path) -> tuple[LiveHub, str]:
    url = f"sqlite:///{tmp_path / 'feed.db'}"
    store = open_store(url)
    publish(store, 1)
    return LiveHub(ToolContext(store, FAST)), url


def test_an_in_process_publish_wakes_the_feed_without_a_poll(tmp_path: Path) -> None:
    """feed_s is an hour: only the publish signal can deliver the update (before: the feed slept
    ``feed_s`` between reads, so the update waited for the next poll)."""
    hub, url = _hub(tmp_path)
    conn = Conn()

    async def main() -> list[str]:
        feed = asyncio.create_task(hub.run(3600.0))
        await _until(lambda: hub.ctx._last_announced == 1, "the feed read version 1")
        hub.subscribe(hub.peer(conn), LATEST)  # type: ignore[arg-type]
        hub.subscribe(hub.peer(conn), OBJ9)  # type: ignore[arg-type]
        writer = open_store(url)  # the mapper's own store object, on another thread
        await asyncio.to_thread(writer.publish, scene(2))
        writer.close()
        await _until(lambda: OBJ9 in conn.sent, "objects/9 updated")
        feed.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await feed
        return conn.sent

    sent = asyncio.run(main())
    hub.ctx.store.close()
    assert sent[0] == LATEST and sent.count(LATEST) == 1  # latest first, once
    assert "list_changed" in sent and OBJ9 in sent  # 9 was merged into 3, 10 removed


def test_latest_is_announced_before_the_new_version_is_read(tmp_path: Path) -> None:
    """The snapshot read (and so the diff) is held back: ``latest`` still goes out; the object URI
    only once the read is let through (before: nothing was sent until the read and diff were done)."""
    hub, url = _hub(tmp_path)
    conn = Conn()
    store = hub.ctx.store
    release = threading.Event()
    reading = threading.Event()
    real = store.at_version

    def slow_at_version(version: int, scene_id: str = "default") -> Any:
        if version >= 2:
            reading.set()
            release.wait(60)
        return real(version, scene_id)

    async def main() -> tuple[list[str], list[str]]:
        feed = asyncio.create_task(hub.run(0.01))
        await _until(lambda: hub.ctx._last_announced == 1, "the feed read version 1")
        store.at_version = slow_at_version  # type: ignore[method-assign]
        hub.subscribe(hub.peer(conn), LATEST)  # type: ignore[arg-type]
        hub.subscribe(hub.peer(conn), OBJ9)  # type: ignore[arg-type]
        writer = open_store(url)
        await asyncio.to_thread(writer.publish, scene(2))
        writer.close()
        await _until(lambda: LATEST in conn.sent, "latest updated while the read is held")
        await _until(reading.is_set, "the diff's read started")
        during = list(conn.sent)
        release.set()
        await _until(lambda: OBJ9 in conn.sent, "objects/9 updated after the read")
        feed.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await feed
        return during, conn.sent

    during, after = asyncio.run(main())
    release.set()
    store.close()
    assert during == [LATEST] and OBJ9 in after and after.count(LATEST) == 1
