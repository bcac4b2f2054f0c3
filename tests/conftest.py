"""Shared store fixtures.

* ``store``: a fresh ``SceneStore``, parametrized over a SQLite file in ``tmp_path`` and a
  PostgreSQL schema of its own at 127.0.0.1:5432 (dropped afterwards). PostgreSQL cases skip with
  a clear message when the server does not answer.
* ``sqlite_url`` / ``sqlite_store``: SQLite only.
* ``pg_url``: a URL whose ``search_path`` is a fresh, empty schema (dropped after the test).
* ``make_snapshot`` / ``evolve_snapshot`` are public in ``scene_model`` for building scenes.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest

from scene_model import SceneStore, open_store

PG_ADMIN_DSN = "host=127.0.0.1 port=5432 user=postgres dbname=test connect_timeout=3"
PG_URL_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/test"

_pg_error: str | None = None
_pg_checked = False


def pg_reachable() -> str | None:
    """None when PostgreSQL answers, else why not (checked once per session)."""
    global _pg_checked, _pg_error
    if not _pg_checked:
        _pg_checked = True
        try:
            with psycopg.connect(PG_ADMIN_DSN) as conn:
                conn.execute("SELECT 1")
        except psycopg.Error as exc:
            _pg_error = f"PostgreSQL at 127.0.0.1:5432 (user postgres, db test) is unreachable: {exc}"
    return _pg_error


def pg_schema_url(schema: str) -> str:
    return f"{PG_URL_BASE}?options=-csearch_path%3D{schema}"


@pytest.fixture
def pg_url() -> Iterator[str]:
    """A PostgreSQL URL bound to a fresh schema ``cr_test_<random>``; dropped afterwards."""
    why = pg_reachable()
    if why is not None:
        pytest.skip(why)
    schema = f"cr_test_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
        conn.execute(f'CREATE SCHEMA "{schema}"')
    try:
        yield pg_schema_url(schema)
    finally:
        with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as conn:
            conn.execute("SET lock_timeout = '20s'")  # fail, not hang, if a store was left mid-transaction
            conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'scene.db'}"


@pytest.fixture
def sqlite_store(sqlite_url: str) -> Iterator[SceneStore]:
    s = open_store(sqlite_url)
    try:
        yield s
    finally:
        s.close()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh store URL, SQLite file or PostgreSQL schema."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'scene.db'}"
    url: str = request.getfixturevalue("pg_url")
    return url


@pytest.fixture
def store(store_url: str) -> Iterator[SceneStore]:
    """A fresh, empty store on each backend."""
    s = open_store(store_url)
    try:
        yield s
    finally:
        s.close()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Let servers' background model loads (``server._models.ModelWarmup``, native code on a daemon
    thread) finish before the interpreter exits: a process that exits while ctranslate2 is still loading
    Whisper aborts ("terminate called without an active exception", exit 134) after every test passed."""
    import threading

    for t in threading.enumerate():
        if t.name == "model-warmup" and t.is_alive():
            t.join(timeout=120)
