"""Fixtures for the tools tests: a real SQLite store holding the hand-made room, and a context."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from scene_fixture import publish

from scene_model import SceneStore, open_store
from tools import SearchConfig, ToolConfig, ToolContext

FAST = ToolConfig(search=SearchConfig(embeddings=False))


@pytest.fixture
def room_store(tmp_path: Path) -> Iterator[SceneStore]:
    s = open_store(f"sqlite:///{tmp_path / 'room.db'}")
    publish(s, 2)
    try:
        yield s
    finally:
        s.close()


@pytest.fixture
def ctx(room_store: SceneStore) -> ToolContext:
    """A context on version 2 of the room, simulated clock and robot, no embeddings (fast)."""
    return ToolContext(room_store, FAST)
