"""A state change and the event that reports it commit together (the outbox pattern): a process that
dies between the two loses neither alone. The fault: the process "dies" (an exception no handler
catches) at the moment it writes the event row; afterwards the store's proposals and missions are
exactly what their last events said (before, the change had committed in its own transaction and
its event was lost)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from scene_fixture import FAST, publish
from sqlalchemy import event

from router import ConfirmationGate
from scene_model import AgentStateStore, open_store
from tools import ToolContext, execute, server_context


class Died(BaseException):
    """The process ends here: nothing after it runs (no ``except Exception`` catches it)."""


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'o.db'}"
    return str(request.getfixturevalue("pg_url"))


@pytest.fixture
def ctx(url: str) -> Iterator[ToolContext]:
    store = open_store(url)
    publish(store, 1)
    c = server_context(store, FAST)
    yield c
    c.close_state()
    store.close()


def _die_at_event(ctx: ToolContext, *needles: str) -> list[int]:
    """Arm the fault: the next write of an event row whose arguments hold every needle kills the
    process."""
    fired: list[int] = []

    def before(conn: Any, cursor: Any, statement: str, params: Any, context: Any, many: bool) -> None:
        if (
            not fired
            and statement.lstrip().startswith("INSERT INTO agent_event")
            and all(n in str(params) for n in needles)
        ):
            fired.append(1)
            raise Died

    event.listen(ctx.state._engine, "before_cursor_execute", before)
    return fired


def _last_event(url: str, type_: str, key: str, value: str) -> dict[str, Any] | None:
    """The newest stored event of ``type_`` whose data has ``key == value`` (read after a restart)."""
    state = AgentStateStore(url)
    try:
        got = [r.data for r in state.event_log().since(0) if r.type == type_ and r.data.get(key) == value]
    finally:
        state.close()
    return got[-1] if got else None


def test_an_acceptance_and_its_event_commit_together(ctx: ToolContext, url: str) -> None:
    pid = execute(ctx, "navigate_to", {"object_id": 1}, "s").proposal.proposal_id  # type: ignore[attr-defined]
    fired = _die_at_event(ctx, "proposal", '"status":"accepted"')  # the acceptance's event
    with pytest.raises(Died):
        ConfirmationGate(ctx).accept(pid, role="operator")
    assert fired
    after = AgentStateStore(url)  # the restart reads what the dead process left
    try:
        stored = after.get_proposal(pid)
        assert stored is not None
        last = _last_event(url, "proposal", "proposal_id", pid)
        assert last is not None and last["status"] == stored.state == "pending"  # neither, not one of two
        assert after.outbox(pid) is None  # nothing queued for the robot
    finally:
        after.close()
    # the next acceptance (the fault is spent) commits both
    ConfirmationGate(ctx).accept(pid, role="operator")
    last = _last_event(url, "proposal", "proposal_id", pid)
    assert last is not None and last["status"] == "accepted" and last["mission_id"] is not None


def test_a_mission_update_and_its_event_commit_together(ctx: ToolContext, url: str) -> None:
    pid = execute(ctx, "navigate_to", {"object_id": 1}, "s").proposal.proposal_id  # type: ignore[attr-defined]
    ConfirmationGate(ctx).accept(pid, role="operator")
    m = ctx.state.mission_of(pid)
    assert m is not None and m.state == "accepted"
    fired = _die_at_event(ctx, "mission")
    deadline = time.monotonic() + 30
    with pytest.raises(Died):
        while time.monotonic() < deadline:  # the robot's next update (it starts driving) is recorded
            ctx.advance()
            time.sleep(0.02)
    assert fired
    stored = ctx.state.mission_of(pid)
    last = _last_event(url, "mission", "proposal_id", pid)
    assert stored is not None and last is not None
    assert last["status"] == stored.state == "accepted"
