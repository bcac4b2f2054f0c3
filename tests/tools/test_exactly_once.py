"""Exactly-once release across processes: the conditional accept, the outbox and the dispatcher lease."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from accept_race_worker import race, stage
from scene_fixture import FAST, publish

from router import ConfirmationGate
from scene_model import AgentStateStore, StoreUnavailableError, open_store
from tools import Pose2D, ProposalStateError, ToolContext, WallClock, execute

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.postgres
@pytest.mark.slow
def test_two_workers_race_every_acceptance(pg_url: str, tmp_path: Path) -> None:
    n = int(os.environ.get("COGREAL_RACE_N", "200"))
    state = AgentStateStore(pg_url)
    try:
        ids = stage(state, n)
        outs = race(pg_url, ids, tmp_path, timeout_s=150)
        assert outs[0]["errors"] == [] and outs[1]["errors"] == []
        for pid in ids:  # each proposal: one worker released it, the other was told duplicate
            got = sorted(o["statuses"][pid] for o in outs)
            assert got == ["duplicate", "executed"], (pid, got)
        starts = outs[0]["starts"] + outs[1]["starts"]
        assert sorted(starts) == sorted(ids)  # every proposal reached the robot exactly once
        assert outs[0]["sent"] + outs[1]["sent"] == n
        rows = state.outbox_rows()
        assert len(rows) == n and {r.state for r in rows} == {"sent"}
        assert {p.state for p in state.list_proposals()} == {"accepted"}
        missions = state.missions()
        assert sorted(m.proposal_id for m in missions) == sorted(ids)
        # one dispatcher per robot: whoever held the lease sent them all (the other only waited)
        assert {m.worker for m in missions} == {rows[0].claimed_by}
        assert sorted(o["sent"] for o in outs) == [0, n]
    finally:
        state.close()


def test_accept_is_conditional_and_queues_one_release(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'a.db'}"
    a, b = AgentStateStore(url), AgentStateStore(url)  # two handles, as two processes would hold
    (pid,) = stage(a, 1)
    assert a.accept_proposal(pid, "ok", time.time(), "robot") is not None
    assert b.accept_proposal(pid, "ok", time.time(), "robot") is None  # no longer pending
    assert b.move_proposal(pid, "declined", "late", time.time()) is None
    assert [r.proposal_id for r in b.outbox_rows()] == [pid]
    claimed = a.claim_queued_one(pid, "w1", time.time())
    assert claimed is not None and b.claim_queued_one(pid, "w2", time.time()) is None
    assert b.claim_queued("robot", "w2", time.time()) == []
    a.close()
    b.close()


def test_accepting_an_expired_proposal_queues_nothing(tmp_path: Path) -> None:
    st = AgentStateStore(f"sqlite:///{tmp_path / 'e.db'}")
    (pid,) = stage(st, 1)
    rec = st.get_proposal(pid)
    assert rec is not None
    assert st.accept_proposal(pid, "late", rec.expires_at + 1.0, "robot") is None
    assert st.outbox_rows() == []
    assert [r.proposal_id for r in st.expire_due(rec.expires_at + 1.0, "expired")] == [pid]
    st.close()


def test_restart_keeps_pending_proposals_and_never_resends(tmp_path: Path) -> None:
    """A server that stops (any way) and starts again on the same store: a pending proposal is still
    pending (or expired with a reason), a claimed-but-unfinished release is failed, not re-sent."""
    url = f"sqlite:///{tmp_path / 'r.db'}"
    store = open_store(url)
    publish(store, 1)
    ctx = ToolContext(store, FAST, clock=WallClock(), state=AgentStateStore(url))
    kept = execute(ctx, "navigate_to", {"object_id": 1}, "s1").proposal  # type: ignore[attr-defined]
    sent = execute(ctx, "navigate_to", {"object_id": 1}, "s2").proposal  # type: ignore[attr-defined]
    ConfirmationGate(ctx).accept(sent.proposal_id, role="operator")
    torn = execute(ctx, "navigate_to", {"object_id": 1}, "s3").proposal  # type: ignore[attr-defined]
    ctx.proposals.mark(torn.proposal_id, "accepted")
    assert ctx.state.claim_queued_one(torn.proposal_id, "dead-worker", time.time()) is not None
    # the process is gone: a fresh context on the same database (nothing shared in memory)
    ctx2 = ToolContext(open_store(url), FAST, clock=WallClock(), state=AgentStateStore(url))
    ctx2.robot.set_pose(Pose2D(x=0.0, y=0.0, yaw=0.0))
    assert ctx2.proposals.get(kept.proposal_id).status == "pending"
    assert ctx2.session("s1", create=False).history  # the dialogue survived too
    assert ctx2.dispatcher.drain() == []  # nothing queued: the accepted one was sent before
    row = ctx2.state.outbox(torn.proposal_id)
    assert row is not None and row.state == "failed" and "server_restarted" in (row.error or "")
    m = ctx2.state.mission_of(sent.proposal_id)
    assert m is not None and m.state == "failed" and m.cause == "server_restarted"
    with pytest.raises(ProposalStateError):
        ctx2.proposals.mark(sent.proposal_id, "accepted")
    out = ConfirmationGate(ctx2).accept(sent.proposal_id, role="operator")
    assert out.status.value == "duplicate"
    p = ctx2.proposals.get(kept.proposal_id)
    ctx_future = ToolContext(
        open_store(url), FAST, clock=_Later(p.expires_at + 1), state=AgentStateStore(url)
    )
    gone = ctx_future.proposals.get(kept.proposal_id)
    assert gone.status == "expired" and gone.message == "expired before it was accepted"


class _Later(WallClock):
    def __init__(self, t: float) -> None:
        self.t = t

    def now(self) -> float:
        return self.t


_HOLDER = """
import sys, time
from scene_model import AgentStateStore
lease = AgentStateStore(sys.argv[1]).lease("robot")
assert lease.try_acquire()
print("held", flush=True)
time.sleep(120)
"""


@pytest.mark.postgres
def test_dispatcher_lease_fails_over_when_its_process_is_killed(pg_url: str, tmp_path: Path) -> None:
    """``kill -9`` of the dispatching process: PostgreSQL drops its connection and with it the
    advisory lock, and another process's dispatcher takes the robot over."""
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, pg_url], env=env, stdout=subprocess.PIPE, text=True
    )
    state = AgentStateStore(pg_url)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        lease = state.lease("robot")
        assert not lease.try_acquire()  # one dispatcher per robot
        assert state.lease("another-robot").try_acquire()  # per robot, not global
        holder.kill()
        holder.wait()
        t0 = time.monotonic()
        while not lease.try_acquire():
            assert time.monotonic() - t0 < 5.0, "the lease was not free 5 s after its holder died"
            time.sleep(0.05)
        lease.release()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        if holder.stdout is not None:
            holder.stdout.close()
        state.close()


def test_a_store_outage_does_not_stop_the_robot_or_the_tick(tmp_path: Path) -> None:
    """The robot's updates and the timer's expiry/dispatch run against the store; when it is
    unreachable they are skipped (and counted), the robot keeps its mission, the tick goes on."""
    url = f"sqlite:///{tmp_path / 'o.db'}"
    store = open_store(url)
    publish(store, 1)
    ctx = ToolContext(store, FAST, state=AgentStateStore(url))
    p = execute(ctx, "navigate_to", {"object_id": 1}, "s").proposal  # type: ignore[attr-defined]
    ConfirmationGate(ctx).accept(p.proposal_id, role="operator")

    def down(*_a: object, **_k: object) -> None:
        raise StoreUnavailableError("connection refused")

    ctx.state.record_mission = down  # type: ignore[method-assign]
    ctx.state.expire_due = down  # type: ignore[method-assign,assignment]
    for _ in range(40):
        ctx.advance(0.5)
    assert ctx.dispatcher.unrecorded > 0
    assert ctx.robot.missions()[0].status in ("running", "arrived")


def test_a_release_nobody_sent_in_time_is_failed_not_sent_late(tmp_path: Path) -> None:
    """Accepted while no dispatcher was alive (the accepting process died before sending): the
    next dispatcher, coming up later than ``dispatch_wait_s``, fails it instead of driving the robot
    on a goal the operator was told had not been sent."""
    url = f"sqlite:///{tmp_path / 'q.db'}"
    state = AgentStateStore(url)
    (fresh,) = stage(state, 1)
    t_accept = time.time()
    assert state.accept_proposal(fresh, "ok", t_accept, "robot") is not None
    store = open_store(url)
    publish(store, 1)
    ctx = ToolContext(
        store, FAST, clock=_Later(t_accept + FAST.dispatch_wait_s + 1), state=AgentStateStore(url)
    )
    ctx.robot.set_pose(Pose2D(x=0.0, y=0.0, yaw=0.0))
    assert ctx.dispatcher.drain() == []
    row = ctx.state.outbox(fresh)
    assert row is not None and row.state == "failed" and "nothing was sent" in (row.error or "")
    assert ctx.robot.missions() == [] and ctx.dispatcher.sent == 0
    # a row queued just now is sent by the same drain
    (now_one,) = stage(state, 1)
    assert state.accept_proposal(now_one, "ok", t_accept + FAST.dispatch_wait_s + 1, "robot") is not None
    assert ctx.dispatcher.drain() == [now_one]
    assert [m.proposal_id for m in ctx.robot.missions()] == [now_one]


def test_a_mission_id_reused_by_the_next_dispatcher_does_not_answer_for_an_older_proposal(
    tmp_path: Path,
) -> None:
    """Old code: mission ids count per process (``m1``, ``m2``...), so after a restart (or a
    failover) the new dispatcher's ``m1`` answered for the dead one's ``m1``: the status of an older
    proposal was another proposal's live mission. Now the live record counts only when it is that
    proposal's; else the stored mission answers."""
    url = f"sqlite:///{tmp_path / 'ids.db'}"
    store = open_store(url)
    publish(store, 1)
    ctx = ToolContext(store, FAST, clock=WallClock(), state=AgentStateStore(url))
    old = execute(ctx, "navigate_to", {"object_id": 1}, "s1").proposal  # type: ignore[attr-defined]
    first = ConfirmationGate(ctx).accept(old.proposal_id, role="operator")
    assert first.mission is not None
    ctx.close_state()
    ctx2 = ToolContext(open_store(url), FAST, clock=WallClock(), state=AgentStateStore(url))
    new = execute(ctx2, "navigate_to", {"object_id": 2}, "s2").proposal  # type: ignore[attr-defined]
    second = ConfirmationGate(ctx2).accept(new.proposal_id, role="operator")
    assert second.mission is not None and second.mission.mission_id == first.mission.mission_id  # reused
    got = ctx2.dispatcher.mission(ctx2.proposals.get(old.proposal_id))
    assert got.proposal_id == old.proposal_id
    assert (got.status, got.cause) == ("failed", "server_restarted")
    ctx2.close_state()
