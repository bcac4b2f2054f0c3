"""What the app's shutdown closes: the tool context it built (its event feed thread, its dispatcher lease,
its agent state store), also when the caller handed in the store (``cogreal demo``, the benchmarks), and
nothing the caller owns. Before, an app over a caller's store left its event feed polling the database
20 times a second after shutdown, one more thread per app: a process that served several apps in turn
(the streaming benchmark's passes) ran them all."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parents[1] / "tools"))

from scene_fixture import publish

from scene_model import open_store
from server import ServerSettings, create_app
from tools import SearchConfig, ToolConfig, ToolContext, server_context

OP = {"Authorization": "Bearer dev-operator"}
CFG = ToolConfig(search=SearchConfig(embeddings=False))


def _feeds() -> int:
    return sum(1 for t in threading.enumerate() if t.name == "event-feed" and t.is_alive())


def test_an_app_over_a_callers_store_stops_its_event_feed_and_keeps_the_store(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'demo.db'}")
    publish(store, 1)
    before = _feeds()
    for _ in range(3):  # apps in turn on one store, as the benchmark's passes are
        app = create_app(ServerSettings(tools=CFG, preload_models=False), store=store)
        feed = app.state.ctx.events._thread
        with TestClient(app, base_url="http://127.0.0.1:8000") as client:
            assert client.get("/v1/scene", headers=OP).status_code == 200
            assert feed.is_alive()
        feed.join(timeout=5.0)
        assert not feed.is_alive(), "the app's event feed outlived its shutdown"
    assert _feeds() == before
    assert store.latest_version() == 1  # the caller's store is still open


def test_an_app_over_a_callers_context_leaves_it_running(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'server.db'}")
    publish(store, 1)
    ctx: ToolContext = server_context(store, CFG)
    try:
        app = create_app(ServerSettings(tools=CFG, preload_models=False), ctx=ctx)
        with TestClient(app, base_url="http://127.0.0.1:8000") as client:
            assert client.get("/v1/scene", headers=OP).status_code == 200
        assert ctx.events._thread.is_alive()  # the caller's to close
    finally:
        ctx.close_state()
        store.close()
