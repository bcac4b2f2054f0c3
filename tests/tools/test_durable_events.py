"""The durable event sequence (``agent_event``, layout 6) and ``DurableEventBus``'s fan-out across
processes: every event once, in ``seq`` order, resumable from the table."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from scene_fixture import FAST, scene
from sqlalchemy import create_engine, text

from scene_model import STORE_SCHEMA_VERSION, AgentStateStore, open_store
from tools import DurableEventBus, Event, ToolContext, WallClock, server_context

ROOT = Path(__file__).resolve().parents[2]
PUBLISHER = Path(__file__).with_name("event_publisher.py")


def _collect(bus: DurableEventBus) -> tuple[list[Event], threading.Event]:
    got: list[Event] = []
    more = threading.Event()

    def on(e: Event) -> None:
        got.append(e)
        more.set()

    bus.subscribe(on)
    return got, more


def _wait_for(got: list[Event], n: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        time.sleep(0.02)


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'ev.db'}"
    return str(request.getfixturevalue("pg_url"))


def test_append_gives_increasing_seqs_and_dedupe_is_one_row(url: str) -> None:
    state = AgentStateStore(url)
    log = state.event_log()
    try:
        a, new_a = log.append("memory", {"i": 1}, session_id="s", timestamp=1.0)
        b, _ = log.append("scene_version", {"version": 3}, session_id=None, timestamp=2.0, dedupe="sv:3")
        c, new_c = log.append("scene_version", {"version": 3}, session_id=None, timestamp=3.0, dedupe="sv:3")
        assert new_a and a < b and (c, new_c) == (b, False)
        rows = log.since(0)
        assert [(r.seq, r.type, r.session_id, r.data) for r in rows] == [
            (a, "memory", "s", {"i": 1}),
            (b, "scene_version", None, {"version": 3}),
        ]
        assert log.since(a) == rows[1:]
    finally:
        state.close()


def test_pruning_keeps_the_newest_by_count_and_bytes_and_never_restarts_the_seq(url: str) -> None:
    state = AgentStateStore(url)
    log = state.event_log()
    try:
        seqs = [
            log.append("memory", {"pad": "x" * 100}, session_id=None, timestamp=float(i))[0]
            for i in range(30)
        ]
        assert log.prune(keep=10, max_bytes=None) == 20
        assert [r.seq for r in log.since(0)] == seqs[-10:]
        size = log.since(0)[0].data and len('{"pad":"' + "x" * 100 + '"}')
        assert log.prune(keep=10, max_bytes=3 * size + 1) == 7
        oldest, newest, nbytes = log.bounds()
        assert (oldest, newest, nbytes) == (seqs[-3], seqs[-1], 3 * size)
        assert log.prune(keep=10, max_bytes=1) == 2  # the newest always stays
        nxt, _ = log.append("memory", {}, session_id=None, timestamp=99.0)
        assert nxt > seqs[-1]
    finally:
        state.close()


def test_a_layout_5_store_gets_the_event_table(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.db'}"
    open_store(url).close()
    eng = create_engine(url)
    with eng.begin() as conn:  # what a layout-5 release left behind
        conn.execute(text("DROP TABLE agent_event"))
        conn.execute(text("UPDATE schema_meta SET value = '5' WHERE key = 'store_schema_version'"))
    open_store(url).close()
    with eng.connect() as conn:
        v = conn.execute(text("SELECT value FROM schema_meta WHERE key = 'store_schema_version'")).scalar()
        assert v == str(STORE_SCHEMA_VERSION) == "6"
        assert conn.execute(text("SELECT count(*) FROM agent_event")).scalar() == 0
    eng.dispose()


def test_an_event_published_by_one_bus_reaches_the_other_once_in_order(url: str) -> None:
    sa, sb = AgentStateStore(url), AgentStateStore(url)
    a = DurableEventBus(sa.event_log(), WallClock())
    b = DurableEventBus(sb.event_log(), WallClock())
    try:
        got_a, _ = _collect(a)
        got_b, _ = _collect(b)
        for i in range(40):
            (a if i % 2 else b).publish("memory", {"i": i}, session_id="s1")
        _wait_for(got_a, 40)
        _wait_for(got_b, 40)
        assert [e.data["i"] for e in got_a] == list(range(40))
        assert [e.seq for e in got_b] == [e.seq for e in got_a]
        assert [e.seq for e in b.since(got_a[9].seq)] == [e.seq for e in got_a[10:]]
        # a bus started later resumes from the table (a restart, another worker)
        sc = AgentStateStore(url)
        c = DurableEventBus(sc.event_log(), WallClock())
        assert [e.data["i"] for e in c.since(got_a[29].seq)] == list(range(30, 40))
        c.close()
        sc.close()
    finally:
        a.close()
        b.close()
        sa.close()
        sb.close()


def test_a_subscriber_that_raises_does_not_stop_the_feed(tmp_path: Path) -> None:
    state = AgentStateStore(f"sqlite:///{tmp_path / 'ev.db'}")
    bus = DurableEventBus(state.event_log(), WallClock())
    try:

        def broken(e: Event) -> None:
            raise RuntimeError("subscriber bug")

        bus.subscribe(broken)
        got, _ = _collect(bus)
        for i in range(3):
            bus.publish("memory", {"i": i})
        _wait_for(got, 3)
        assert [e.data["i"] for e in got] == [0, 1, 2]
    finally:
        bus.close()
        state.close()


@pytest.mark.postgres
def test_concurrent_publishers_in_two_processes_are_seen_gap_free_in_commit_order(pg_url: str) -> None:
    """Two processes, four threads each, publish at the same time; a listener in a third process
    (this one) sees every event exactly once, in ``seq`` order (PostgreSQL hands out sequence
    numbers at insert, so without the publish lock a reader could skip a late-committing one)."""
    n = 150
    state = AgentStateStore(pg_url)
    bus = DurableEventBus(state.event_log(), WallClock())
    try:
        got, _ = _collect(bus)
        env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
        start_at = time.time() + 3.0
        procs = [
            subprocess.Popen([sys.executable, str(PUBLISHER), pg_url, name, str(n), str(start_at)], env=env)
            for name in ("w1", "w2")
        ]
        for p in procs:
            assert p.wait(120) == 0
        _wait_for(got, 2 * 4 * n)
        seqs = [e.seq for e in got]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs) == 2 * 4 * n
        assert [e.seq for e in bus.since(0)] == seqs  # the table holds what the feed delivered
        for name in ("w1", "w2"):
            for t in range(4):
                mine = [e.data["i"] for e in got if e.data["who"] == f"{name}.{t}"]
                assert mine == list(range(n))  # each thread's events in the order it published them
    finally:
        bus.close()
        state.close()


def test_workers_announce_every_version_of_their_scene_once_in_order(url: str) -> None:
    """Several versions between two polls are each announced (oldest first), with their scene; a
    worker that starts later continues from the log's last announcement, and another scene's
    versions are not this server's."""
    store = open_store(url)
    a = server_context(store, FAST)
    assert a.poll_scene() is None  # nothing published yet: it announces from version 1 on
    for v in (1, 2, 3):
        store.publish(scene(v) if v < 3 else scene(2).model_copy(update={"version": 3}))
    assert a.poll_scene() == 3
    store.publish(scene(2).model_copy(update={"version": 4}))
    store.publish(scene(2).model_copy(update={"version": 5}))
    store.publish(scene(1).model_copy(update={"scene_id": "other"}))
    b = server_context(store, FAST)  # starts now: the log announced up to 3
    assert b.poll_scene() == 5
    assert a.poll_scene() == 5  # its 4 and 5 are the same events
    events = [e for e in a.events.since(0) if e.type == "scene_version"]
    assert [(e.data["scene_id"], e.data["version"]) for e in events] == [("default", v) for v in range(1, 6)]
    other = server_context(store, FAST.model_copy(update={"scene_id": "other"}))
    assert other.poll_scene() == 1
    last = a.events.since(0)[-1]
    assert last.data == {"scene_id": "other", "version": 1}
    assert not last.concerns_scene("default") and last.concerns_scene("other")
    for ctx in (a, b, other):
        ctx.close_state()
    alone = ToolContext(store, FAST)  # a first poll with versions stored announces the newest
    assert alone.poll_scene() == 5
    assert [e.data["version"] for e in alone.events.since(0)] == [5]
    store.close()
