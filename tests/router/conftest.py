"""Router fixtures (the room itself is in ``router_scenes.py``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from router_scenes import room

from scene_model import SceneModel, SceneStore, open_store


@pytest.fixture
def scene() -> SceneModel:
    return room()


@pytest.fixture
def room_store(tmp_path: Path) -> Iterator[SceneStore]:
    s = open_store(f"sqlite:///{tmp_path / 'router.db'}")
    s.publish(room())
    try:
        yield s
    finally:
        s.close()
