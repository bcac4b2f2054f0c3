"""``mission_status`` on a worker that does not drive the robot answers from the store: two server
contexts on one PostgreSQL store (two workers' state in one test process; the HTTP version with two
``cogreal serve`` processes is in tests/server/test_workers.py)."""

from __future__ import annotations

import threading
import time

import pytest
from scene_fixture import FAST, publish

from router import ConfirmationGate
from scene_model import open_store
from tools import UnknownMissionError, execute, server_context


@pytest.mark.postgres
def test_mission_status_on_the_other_worker_reads_the_store(pg_url: str) -> None:
    store = open_store(pg_url)
    publish(store, 1)
    a, b = server_context(store, FAST), server_context(store, FAST)
    try:
        assert a.dispatcher.lead() and not b.dispatcher.lead()  # a drives the robot
        pid = execute(b, "navigate_to", {"object_id": 1}, "s").proposal.proposal_id  # type: ignore[attr-defined]
        info = ConfirmationGate(a).accept(pid, role="operator").mission
        assert info is not None
        mid = info.mission_id
        seen: list[str] = []
        deadline = time.monotonic() + 60
        while True:  # a's tick drives it; b follows it from the store
            a.advance()
            got = execute(b, "mission_status", {}, "s")
            assert [m.mission_id for m in got.missions] == [mid]  # type: ignore[attr-defined]
            status = got.missions[0].status  # type: ignore[attr-defined]
            stored = a.state.mission_of(pid)
            assert stored is not None
            if not seen or seen[-1] != status:
                seen.append(status)
            if status == "arrived":
                break
            assert got.robot.moving and got.robot.mission_id == mid and got.robot.pose is None  # type: ignore[attr-defined]
            assert time.monotonic() < deadline, seen
            time.sleep(0.05)
        assert seen[-1] == "arrived" and set(seen) <= {"accepted", "running", "arrived"}
        by_id = execute(b, "mission_status", {"mission_id": mid}, "s")
        assert by_id.missions[0].status == "arrived" and not by_id.robot.moving  # type: ignore[attr-defined]
        assert execute(a, "mission_status", {"mission_id": mid}, "s").missions[0].status == "arrived"  # type: ignore[attr-defined]
        with pytest.raises(UnknownMissionError):
            execute(b, "mission_status", {"mission_id": "m999"}, "s")
    finally:
        for c in (a, b):
            c.close_state()
        store.close()


@pytest.mark.postgres
def test_cancel_on_the_other_worker_stops_the_dispatchers_mission(pg_url: str) -> None:
    """The stop request reaches the robot whichever worker takes it: the other worker asks the
    dispatcher through the event log and reports what the store then says."""
    store = open_store(pg_url)
    publish(store, 1)
    a, b = server_context(store, FAST), server_context(store, FAST)
    stop = threading.Event()

    def tick() -> None:  # a's server timer
        while not stop.is_set():
            a.advance()
            time.sleep(0.02)

    ticker = threading.Thread(target=tick, daemon=True)
    try:
        assert a.dispatcher.lead() and not b.dispatcher.lead()
        pid = execute(b, "navigate_to", {"object_id": 1}, "s").proposal.proposal_id  # type: ignore[attr-defined]
        info = ConfirmationGate(a).accept(pid, role="operator").mission
        assert info is not None
        ticker.start()
        got = execute(b, "cancel_mission", {"mission_id": info.mission_id}, "s")
        assert got.cancelled == [info.mission_id]  # type: ignore[attr-defined]
        m = a.state.mission_of(pid)
        assert m is not None and m.state == "cancelled"
        assert a.robot.state().mission_id is None and not a.robot.state().moving
        assert execute(b, "cancel_mission", {}, "s").cancelled == []  # type: ignore[attr-defined]
    finally:
        stop.set()
        if ticker.is_alive():
            ticker.join(5)
        for c in (a, b):
            c.close_state()
        store.close()
