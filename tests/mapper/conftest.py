"""Mapper fixtures: tiny synthetic sequences, and the shared real recordings when present."""

from __future__ import annotations

from pathlib import Path

import pytest

from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
ICL = DATA / "icl_livingroom1_micro"
REDWOOD5 = DATA / "redwood_rgbd_5"

TINY_K = Intrinsics(width=80, height=60, fx=65.0, fy=65.0, cx=39.5, cy=29.5)


def need(path: Path) -> Path:
    if not path.is_dir():
        pytest.skip(f"real data {path} is absent (see ../shared/data/README.md)")
    return path


@pytest.fixture
def icl_root() -> Path:
    return need(ICL)


@pytest.fixture
def redwood5_root() -> Path:
    return need(REDWOOD5)


@pytest.fixture(scope="session")
def tiny_synthetic() -> SyntheticDataset:
    """12 frames at 80x60 along a short arc of the bundled living room."""
    return SyntheticDataset(intrinsics=TINY_K, trajectory=OrbitTrajectory(frames=12, revolutions=12 / 240))
