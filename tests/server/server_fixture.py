"""Helpers for the server tests: a real uvicorn on loopback serving the hand-made room (real SQLite)."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
from fastapi import FastAPI

sys.path.insert(0, str(Path(__file__).parents[1] / "tools"))

from live_http import serve_in_thread
from scene_fixture import publish

from scene_model import open_store
from server import ServerSettings, create_app
from tools import SearchConfig, ToolConfig, ToolContext

AGENT = {"Authorization": "Bearer dev-agent"}
VIEWER = {"Authorization": "Bearer dev-viewer"}
OPERATOR = {"Authorization": "Bearer dev-operator"}


@dataclass
class Live:
    url: str
    app: FastAPI
    ctx: ToolContext

    def client(self, headers: dict[str, str] | None = None) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers=headers or {}, timeout=10.0)


def make_app(tmp_path: Path, **settings: object) -> tuple[FastAPI, ToolContext]:
    store = open_store(f"sqlite:///{tmp_path / 'server.db'}")
    publish(store, 2)
    cfg = ToolConfig(search=SearchConfig(embeddings=False))
    ctx = ToolContext(store, cfg)  # simulated clock: the robot only moves when a test steps it
    settings.setdefault("max_body_bytes", 100_000)
    return create_app(ServerSettings(tools=cfg, **settings), ctx=ctx), ctx  # type: ignore[arg-type]


def start_live(tmp_path: Path, **settings: object) -> Iterator[Live]:
    app, ctx = make_app(tmp_path, **settings)
    yield from serve(app, ctx)


def serve(app: FastAPI, ctx: ToolContext, loop: str = "auto") -> Iterator[Live]:
    """Run ``app`` on a real uvicorn on loopback until the generator is closed (``loop="asyncio"`` for
    aiortc, which does not run on uvloop)."""
    try:
        with serve_in_thread(app, loop=loop) as url:
            yield Live(url=url, app=app, ctx=ctx)
    finally:
        ctx.store.close()


def sse_events(lines: Iterable[str]) -> Iterator[tuple[str, dict[str, object]]]:
    """(event name, decoded data) for each ``data:`` line of a server-sent event stream."""
    event = ""
    for line in lines:
        if line.startswith("event: "):
            event = line[7:]
        elif line.startswith("data: "):
            yield event, json.loads(line[6:])
