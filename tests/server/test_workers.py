"""Several server processes on one store (real processes): events reach every worker's SSE clients
from the store's durable sequence, a client resumes on another worker with ``Last-Event-ID``, and
SQLite refuses a second serving process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from scene_fixture import publish
from served_process import ROOT, Served

from scene_model import AgentStateStore, MissionRecord, open_store
from scene_model._agent_records import MISSION_TERMINAL

OP = {"Authorization": "Bearer dev-operator"}


def _remember(s: Served, text: str, session: str = "w") -> None:
    r = httpx.post(
        f"{s.url}/v1/tools/remember",
        json={"text": text, "point": [0.5, 0.5, 0.0]},
        headers={**OP, "X-Session-Id": session},
        timeout=30,
    )
    assert r.status_code == 200, r.text


def _read(s: Served, n: int, last_event_id: int | None = None) -> list[tuple[int, str, dict[str, object]]]:
    """The first ``n`` events of a new stream on ``s`` (after ``last_event_id``): (id, type, data)."""
    headers = dict(OP)
    if last_event_id is not None:
        headers["Last-Event-ID"] = str(last_event_id)
    out: list[tuple[int, str, dict[str, object]]] = []
    with httpx.stream("GET", f"{s.url}/v1/events", params={"limit": n}, headers=headers, timeout=60) as r:
        assert r.status_code == 200
        frame: dict[str, str] = {}
        for line in r.iter_lines():
            if line.startswith(("id:", "event:", "data:")):
                k, _, v = line.partition(":")
                frame[k] = v.strip()
            elif not line and "id" in frame:
                out.append((int(frame["id"]), frame["event"], json.loads(frame["data"])["data"]))
                frame = {}
            elif not line:
                assert frame.get("event") != "gap", frame
                frame = {}
    return out


def _memory_texts(events: list[tuple[int, str, dict[str, object]]]) -> list[str]:
    return [str(d["added"]["text"]) for _, t, d in events if t == "memory" and "added" in d]  # type: ignore[index]


@pytest.mark.postgres
@pytest.mark.slow
def test_sse_resumes_on_another_worker_with_last_event_id(pg_url: str, tmp_path: Path) -> None:
    store = open_store(pg_url)
    publish(store, 1)
    store.close()
    a = Served(pg_url, tmp_path / "a.log")
    b = Served(pg_url, tmp_path / "b.log")
    try:
        # a client on A sees what both workers publish, in one order
        got: list[tuple[int, str, dict[str, object]]] = []
        reader = threading.Thread(target=lambda: got.extend(_read(a, 4)))
        reader.start()
        time.sleep(1.0)  # the stream is open (the events it must see come after it)
        for i, s in enumerate((a, b, a, b)):
            _remember(s, f"before-{i}")
        reader.join(60)
        assert _memory_texts(got) == [f"before-{i}" for i in range(4)]
        seqs = [seq for seq, _, _ in got]
        assert seqs == sorted(seqs)
        # the client is away; both workers publish; A dies (kill -9)
        for i, s in enumerate((b, a, b, a, b)):
            _remember(s, f"missed-{i}")
        a.kill()
        # it reconnects to B with the last id it saw: every missed event, in order, nothing else
        resumed = _read(b, 5, last_event_id=seqs[-1])
        assert _memory_texts(resumed) == [f"missed-{i}" for i in range(5)]
        assert [seq for seq, _, _ in resumed] == sorted(seq for seq, _, _ in resumed)
        assert resumed[0][0] > seqs[-1]
        # a restarted A serves the same sequence
        a = Served(pg_url, tmp_path / "a.log")
        again = _read(a, 5, last_event_id=seqs[-1])
        assert [e[0] for e in again] == [e[0] for e in resumed]
    finally:
        for s in (a, b):
            if s.proc.poll() is None:
                s.stop(signal.SIGTERM)


@pytest.mark.postgres
@pytest.mark.slow
def test_serve_workers_share_the_events_and_stop_cleanly(pg_url: str, tmp_path: Path) -> None:
    store = open_store(pg_url)
    publish(store, 1)
    store.close()
    s = Served(pg_url, tmp_path / "w.log", "--workers", "2")
    try:
        got: list[tuple[int, str, dict[str, object]]] = []
        readers = [threading.Thread(target=lambda: got.extend(_read(s, 6))) for _ in range(3)]
        for t in readers:
            t.start()
        time.sleep(1.5)
        for i in range(6):  # each call lands on either worker
            _remember(s, f"w-{i}")
        for t in readers:
            t.join(60)
        assert sorted(_memory_texts(got)) == sorted([f"w-{i}" for i in range(6)] * 3)
    finally:
        rc, took = s.stop(signal.SIGTERM)
    assert rc == 0, (rc, took, s.log.read_text()[-2000:])


def _serve_cmd(db: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "server.cli", "serve", "--db", db, "--no-embeddings", *extra]


def test_sqlite_refuses_several_workers_and_a_second_server(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'one.db'}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(_serve_cmd(db, "--workers", "2"), cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "needs a PostgreSQL store" in r.stderr, r.stderr
    store = open_store(db)
    publish(store, 1)
    store.close()
    first = Served(db, tmp_path / "first.log")
    try:
        r = subprocess.run(
            _serve_cmd(db, "--port", str(first.port + 1)), cwd=ROOT, env=env, capture_output=True, text=True
        )
        assert r.returncode == 2, r.stderr
        assert f"(pid {first.proc.pid}) already serves the SQLite store" in r.stderr, r.stderr
        assert httpx.get(f"{first.url}/healthz", timeout=5).status_code == 200  # the first one is untouched
    finally:
        first.kill()
    again = Served(db, tmp_path / "again.log")  # kill -9 left the lock file; the OS dropped the lock
    rc, _ = again.stop(signal.SIGTERM)
    assert rc == 0


def _navigate(s: Served, session: str, point: tuple[float, float]) -> str:
    r = httpx.post(
        f"{s.url}/v1/tools/navigate_to",
        json={"point": [point[0], point[1], 0.0]},
        headers={**OP, "X-Session-Id": session},
        timeout=30,
    )
    assert r.status_code == 200, r.text
    return str(r.json()["proposal"]["proposal_id"])


def _ended(state: AgentStateStore, pid: str, timeout: float = 90.0) -> MissionRecord:
    deadline = time.monotonic() + timeout
    while True:
        m = state.mission_of(pid)
        if m is not None and m.state in MISSION_TERMINAL:
            return m
        assert time.monotonic() < deadline, (pid, m)
        time.sleep(0.1)


@pytest.mark.postgres
@pytest.mark.slow
def test_kill_9_of_the_dispatchers_worker_during_20_missions(pg_url: str, tmp_path: Path) -> None:
    """Two workers; 20 missions proposed on one worker and accepted on the other; the worker that
    holds the robot's dispatcher is killed (``kill -9``) while mission 10 drives. The other takes
    over: the next acceptance is executed (within the accepting request's 5 s wait), the mission the
    dead worker was driving ends ``failed`` / ``server_restarted``, every other one arrives, and every
    proposal was claimed and sent once."""
    store = open_store(pg_url)
    publish(store, 1)
    store.close()
    servers = {
        s.proc.pid: s for s in (Served(pg_url, tmp_path / "a.log"), Served(pg_url, tmp_path / "b.log"))
    }
    state = AgentStateStore(pg_url)
    goals = [(6.0, 1.7), (6.0, 1.1)]  # 0.6 m apart in front of the robot's start (6.0, 1.0)
    killed: int | None = None
    pids: list[str] = []
    try:
        for i in range(20):
            live = [s for s in servers.values() if s.proc.poll() is None]
            on, via = live[i % len(live)], live[(i + 1) % len(live)]
            pid = _navigate(on, f"m{i}", goals[i % 2])
            pids.append(pid)
            r = httpx.post(f"{via.url}/v1/proposals/{pid}/accept", headers=OP, timeout=30)
            assert r.status_code == 200 and r.json()["status"] == "executed", r.text
            if i == 9:  # mid-mission: kill the dispatcher's worker
                m = state.mission_of(pid)
                assert m is not None and m.state not in MISSION_TERMINAL, m
                killed = int(m.worker.split(":")[1])
                servers[killed].kill()
                continue
            m = _ended(state, pid)
            if i == 0:  # mission_status on the worker that does not drive the robot: from the store
                other = next(s for p, s in servers.items() if p != int(m.worker.split(":")[1]))
                for args in ({"mission_id": m.mission_id}, {}):
                    r = httpx.post(f"{other.url}/v1/tools/mission_status", json=args, headers=OP, timeout=30)
                    assert r.status_code == 200, r.text
                    got = r.json()["missions"]
                    assert [(x["mission_id"], x["status"]) for x in got] == [(m.mission_id, "arrived")], got
        assert killed is not None
        missions = {p: _ended(state, p) for p in pids}
        survivor = next(p for p in servers if p != killed)
        for i, p in enumerate(pids):
            m = missions[p]
            if i == 9:
                assert (m.state, m.cause) == ("failed", "server_restarted"), m
            else:
                assert m.state == "arrived", (i, m)
            assert int(m.worker.split(":")[1]) == (killed if i <= 9 else survivor), (i, m.worker)
        rows = state.outbox_rows()
        assert sorted(r.proposal_id for r in rows) == sorted(pids)  # one row each: claimed once
        assert all(r.state == "sent" and r.mission_id == missions[r.proposal_id].mission_id for r in rows)
        # mission ids count per process (the survivor's m1 is not the dead worker's m1): a mission is
        # its proposal's row, named by (dispatcher, mission id)
        assert len({(m.worker, m.mission_id) for m in missions.values()}) == 20
    finally:
        state.close()
        for s in servers.values():
            if s.proc.poll() is None:
                s.stop(signal.SIGTERM)
