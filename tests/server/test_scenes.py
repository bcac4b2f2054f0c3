"""Every scene in the store is servable: ``GET /v1/scenes``, ``cogreal serve --scene`` and the default
(the store's only scene, else ``default``)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import pytest
from server_fixture import Live, serve

from scene_model import make_snapshot, open_store
from server import ServerSettings, create_app, serve_cli
from server.scenes_route import choose_scene
from tools import SearchConfig, ToolConfig, ToolContext

VIEWER = {"Authorization": "Bearer dev-viewer"}


@pytest.fixture
def living_room(tmp_path: Path) -> Iterator[Live]:
    store = open_store(f"sqlite:///{tmp_path / 'scenes.db'}")
    store.publish(make_snapshot(1, 12, scene_id="living_room"))
    store.publish(make_snapshot(2, 12, scene_id="living_room"))
    cfg = ToolConfig(scene_id=choose_scene(store, None), search=SearchConfig(embeddings=False))
    ctx = ToolContext(store, cfg)
    yield from serve(create_app(ServerSettings(tools=cfg), ctx=ctx), ctx)


def test_the_only_scene_is_served_and_listed(living_room: Live) -> None:
    """Old code: a store filled with scene ``living_room`` answered ``scene_empty`` on every route."""
    with living_room.client(VIEWER) as c:
        r = c.get("/v1/scenes")
        assert r.status_code == 200
        assert r.json() == {
            "served": "living_room",
            "scenes": [{"scene_id": "living_room", "latest_version": 2, "served": True}],
        }
        summary = c.post("/v1/tools/scene_summary")
        assert summary.status_code == 200, summary.text
        assert summary.json()["scene_version"] == 2
        assert c.get("/v1/scenes", headers={"Authorization": "Bearer nope"}).status_code == 401


def test_choose_scene(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'two.db'}")
    try:
        assert choose_scene(store, None) == "default"  # empty store
        store.publish(make_snapshot(1, 5, scene_id="kitchen"))
        assert choose_scene(store, None) == "kitchen"
        store.publish(make_snapshot(1, 5, scene_id="garage"))
        assert choose_scene(store, None) == "default"  # several: the documented fallback
        assert choose_scene(store, "garage") == "garage"
        assert store.scenes() == {"garage": 1, "kitchen": 1}
    finally:
        store.close()


@pytest.mark.parametrize("bad", ["", "a\x00b", "x" * 201])
def test_serve_scene_flag_is_validated(bad: str) -> None:
    p = argparse.ArgumentParser()
    serve_cli.add_arguments(p)
    with pytest.raises(ValueError, match="--scene"):
        serve_cli.settings_from_args(p.parse_args(["--scene", bad]))
    ok = serve_cli.settings_from_args(p.parse_args(["--scene", "living_room"]))
    assert ok.tools.scene_id == "living_room"
