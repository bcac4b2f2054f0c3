"""Sandbox fixtures: the bundled scenes and corpus (loaded once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

import eval_corpus
from eval_corpus import EvalScene, load_scenes
from eval_corpus._cases import Case, Episode, ReferringCase, load_cases, load_episodes, load_referring

ROOT = Path(eval_corpus.__file__).parent


@pytest.fixture(scope="session")
def scenes() -> dict[str, EvalScene]:
    return load_scenes(ROOT / "scenes")


@pytest.fixture(scope="session")
def cases() -> list[Case]:
    return load_cases(ROOT / "cases.jsonl")


@pytest.fixture(scope="session")
def policy() -> list[Case]:
    return load_cases(ROOT / "policy.jsonl")


@pytest.fixture(scope="session")
def episodes() -> list[Episode]:
    return load_episodes(ROOT / "temporal.jsonl")


@pytest.fixture(scope="session")
def referring() -> list[ReferringCase]:
    return load_referring(ROOT / "referring.jsonl")
