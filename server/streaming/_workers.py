"""The server's work for its stream clients, off the event loop and below the mapper's ingest.

Reading the store for the scene stream (``SplatHub.poll_once``: new artefacts, the mesh cut into TSDF
blocks), choosing a capped client's resident set, and gathering a remote-stereo session's overlays run in
worker threads. On a host that also maps (``cogreal demo``: the mapper in the server's process) that is
CPU the mapper's ingest wants at the same moment, so these threads run ``background_nice`` steps down
(``mapper._threads``, the level of the mapper's own background work: the Gaussian optimiser, the semantic
layer). They were AnyIO's default worker threads, at the server's (and the ingest's) priority: with one
3SLR and one RSIS client connected, about 1.1 CPU-s per 13 s of mapping (``bench/streaming.py --parts
ingest``, ``host_threads_cpu_s``)."""

from __future__ import annotations

import asyncio
import functools
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from mapper import background_priority

T = TypeVar("T")

WORKERS = 2
_pool: ThreadPoolExecutor | None = None
_lock = threading.Lock()


def client_work_pool() -> ThreadPoolExecutor:
    """The process's pool for client work (created on first use; its threads lower their own priority)."""
    global _pool
    with _lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(
                WORKERS, thread_name_prefix="stream-work", initializer=background_priority
            )
        return _pool


async def run_for_clients(fn: Callable[..., T], *args: object) -> T:
    """``fn(*args)`` on the client-work pool, awaited from the event loop."""
    return await asyncio.get_running_loop().run_in_executor(client_work_pool(), functools.partial(fn, *args))
