"""`cogreal serve` as a real process: SIGTERM/SIGINT stop it cleanly, and after ``kill -9`` and a
restart on the same store the agent state is there (pending proposals pending, nothing sent twice)."""

from __future__ import annotations

import signal
from pathlib import Path

import httpx
import pytest
from scene_fixture import publish
from served_process import Served

from scene_model import AgentStateStore, open_store

ROOT = Path(__file__).resolve().parents[2]
OP = {"Authorization": "Bearer dev-operator"}


def _still_pending_or_expired(s: Served, pid: str) -> None:
    """Pending, or expired by its TTL with the reason (a restart under load can outlast the TTL)."""
    p = httpx.get(f"{s.url}/v1/proposals/{pid}", headers=OP).json()
    assert p["status"] == "pending" or (
        p["status"] == "expired" and p["message"] == "expired before it was accepted"
    ), p


def _propose(s: Served, session: str) -> str:
    r = httpx.post(
        f"{s.url}/v1/tools/navigate_to", json={"object_id": 1}, headers={**OP, "X-Session-Id": session}
    )
    assert r.status_code == 200, r.text
    return str(r.json()["proposal"]["proposal_id"])


@pytest.mark.slow
def test_serve_stops_cleanly_and_restarts_with_its_state(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'serve.db'}"
    store = open_store(db)
    publish(store, 1)
    store.close()
    log = tmp_path / "serve.log"
    s = Served(db, log)
    try:
        kept = _propose(s, "a")
        sent = _propose(s, "b")
        r = httpx.post(f"{s.url}/v1/proposals/{sent}/accept", headers=OP)
        assert r.status_code == 200 and r.json()["status"] == "executed", r.text
    finally:
        s.kill()
    s = Served(db, log)
    try:
        _still_pending_or_expired(s, kept)
        again = httpx.post(f"{s.url}/v1/proposals/{sent}/accept", headers=OP).json()
        assert again["status"] == "duplicate"
        hist = httpx.get(f"{s.url}/v1/sessions/a", headers=OP)
        assert hist.status_code == 200 and "navigate_to" in hist.text  # the session outlived the process
    finally:
        rc, took = s.stop(signal.SIGINT)
    assert rc == 0 and took < 5.0, (rc, took, log.read_text()[-2000:])
    s = Served(db, log)
    try:
        _still_pending_or_expired(s, kept)
    finally:
        rc, took = s.stop(signal.SIGTERM)
    assert rc == 0 and took < 5.0, (rc, took, log.read_text()[-2000:])
    state = AgentStateStore(db)
    try:
        rows = state.outbox_rows()
        assert [(r.proposal_id, r.state) for r in rows] == [(sent, "sent")]  # released once
        m = state.mission_of(sent)
        assert m is not None and m.state == "failed" and m.cause == "server_restarted"
        k = state.get_proposal(kept)
        assert k is not None and k.state in ("pending", "expired")
    finally:
        state.close()
