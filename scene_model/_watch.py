"""In-process publish signal: a store's ``publish`` (and ``put_artifact``) tells the watchers in the same
process at once.

A reader beside the writer (the tools server and its MCP version feed, next to a mapper publishing
into the same store from another thread) need not wait for its next poll of ``latest_version``; a
reader in another process still polls (one indexed query). Watchers run on the publishing thread,
after the commit, so they must only hand the news on (e.g. ``loop.call_soon_threadsafe``); an
exception in one is logged and never fails the publish."""

from __future__ import annotations

import itertools
import logging
import threading
from collections.abc import Callable

log = logging.getLogger("cogreal.store")

PublishWatcher = Callable[[str, str, int], None]
"""Called with (store URL, scene id, version) after a version commits."""

ArtifactWatcher = Callable[[str, str, str, int], None]
"""Called with (store URL, scene id, artefact kind, version) after an artefact commits."""

_lock = threading.Lock()
_watchers: dict[int, PublishWatcher] = {}
_artifact_watchers: dict[int, ArtifactWatcher] = {}
_ids = itertools.count(1)


def watch_publishes(watcher: PublishWatcher) -> int:
    """Register ``watcher`` for every publish in this process; returns a handle for ``unwatch_publishes``."""
    with _lock:
        handle = next(_ids)
        _watchers[handle] = watcher
    return handle


def unwatch_publishes(handle: int) -> None:
    with _lock:
        _watchers.pop(handle, None)


def announce(url: str, scene_id: str, version: int) -> None:
    """Tell every watcher that ``version`` of ``scene_id`` in ``url`` committed."""
    with _lock:
        watchers = list(_watchers.values())
    for w in watchers:
        try:
            w(url, scene_id, version)
        except Exception:  # a watcher never fails the publish that already committed
            log.exception("publish watcher failed for %s version %d", scene_id, version)


def watch_artifacts(watcher: ArtifactWatcher) -> int:
    """Register ``watcher`` for every artefact a store of this process writes (``put_artifact``); returns a
    handle for ``unwatch_artifacts``. As with publishes, it runs on the writer's thread after the commit."""
    with _lock:
        handle = next(_ids)
        _artifact_watchers[handle] = watcher
    return handle


def unwatch_artifacts(handle: int) -> None:
    with _lock:
        _artifact_watchers.pop(handle, None)


def announce_artifact(url: str, scene_id: str, kind: str, version: int) -> None:
    """Tell every artefact watcher that the ``kind`` artefact of ``version`` of ``scene_id`` committed."""
    with _lock:
        watchers = list(_artifact_watchers.values())
    for w in watchers:
        try:
            w(url, scene_id, kind, version)
        except Exception:  # never fails the write that already committed
            log.exception("artefact watcher failed for %s %s version %d", scene_id, kind, version)
