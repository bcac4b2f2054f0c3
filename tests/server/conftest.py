"""Fixtures for the server tests (helpers live in server_fixture.py)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from server_fixture import Live, start_live


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    yield from start_live(tmp_path)
