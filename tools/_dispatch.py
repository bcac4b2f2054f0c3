"""Exactly-once release of accepted proposals: the outbox rows that acceptance queued, sent by the
one dispatcher of the robot.

``Dispatcher.release(pid)`` runs in the accepting request. In the process that holds the robot's
lease it claims that proposal's outbox row (``queued`` -> ``sending``, a conditional update) and
sends it at once, so the operator gets the mission back; elsewhere it waits for the lease holder
to send it (``drain`` from the holder's timer), taking the lease over if the holder died. A row still
queued ``wait_s`` after its acceptance (no dispatcher was alive) is failed, never sent late. A row is
claimed once, so it is sent at most once; a row a dead holder claimed but never finished is marked
``failed`` (``server_restarted``), never re-sent, because the robot may have got it.

When a process takes the lease, missions of this robot that another (dead) dispatcher left running
are failed with cause ``server_restarted``: the simulated robot cannot re-attach to a goal it did
not start (a robot adapter that reports its goals could re-attach them instead).

With ``mission_event`` (the server: events are rows of the store's event log) every recorded
mission state carries its ``mission`` event in the same transaction, and a release its proposal's
(``proposal_event``); a state the store did not record is not announced.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable

from scene_model import (
    AgentStateStore,
    EventDraft,
    MissionRecord,
    MissionWrite,
    OutboxRecord,
    ProposalRecord,
    StoreRuntimeError,
)

from ._errors import RobotUnavailableError, ToolError, UnknownMissionError
from ._results import MissionInfo, Proposal, RobotState
from ._robot import RobotGateway

_log = logging.getLogger(__name__)
RESTARTED = "server_restarted"
_ACTIVE = ("accepted", "running")


def agent_state_for(store: object) -> AgentStateStore:
    """The agent state store in ``store``'s database (a SQL scene store on a file or PostgreSQL),
    else a private in-memory one."""
    url = getattr(store, "url", None)
    if isinstance(url, str) and getattr(store, "backend", None) in ("sqlite", "postgresql"):
        if ":memory:" not in url and url not in ("sqlite://", "sqlite:///"):
            return AgentStateStore(url)
    return AgentStateStore("sqlite://")


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


class Dispatcher:
    """Sends one robot's outbox rows; thread-safe. ``now`` is the tools' clock."""

    def __init__(
        self,
        state: AgentStateStore,
        robot: RobotGateway,
        *,
        robot_id: str,
        now: Callable[[], float],
        proposal: Callable[[str], Proposal],
        released: Callable[[ProposalRecord], object],
        wait_s: float = 5.0,
        worker: str | None = None,
        proposal_event: Callable[[ProposalRecord], EventDraft] | None = None,
        mission_event: Callable[[MissionInfo], EventDraft] | None = None,
    ) -> None:
        self.state = state
        self.robot = robot
        self.robot_id = robot_id
        self.worker = worker or worker_name()
        self.adapter = type(robot).__name__
        self._now = now
        self._proposal = proposal
        self._released = released
        self._proposal_event = proposal_event
        self.mission_event = mission_event
        self._sending: set[str] = set()
        self.wait_s = wait_s
        self._lease = state.lease(robot_id)
        self._led = False
        self._lock = threading.RLock()
        self.sent = 0  # rows this process sent to the robot (tests and benchmarks count them)
        self.unrecorded = 0  # mission updates the store refused

    # -- election --------------------------------------------------------------------------------
    def lead(self) -> bool:
        """True when this process is the robot's dispatcher (taking the lease if it is free)."""
        with self._lock:
            if not self._lease.try_acquire():
                return False
            if not self._led:
                self._led = True
                self._recover()
            return True

    def _recover(self) -> None:
        now = self._now()
        self.state.fail_in_flight(self.robot_id, now, f"{RESTARTED}: its dispatcher died while sending")
        for m in self.state.missions(self.robot_id, _ACTIVE):
            if m.worker == self.worker:
                continue
            info = MissionInfo.model_validate(
                {
                    **m.body,
                    "status": "failed",
                    "cause": RESTARTED,
                    "updated_at": now,
                    "message": "the server that dispatched it stopped; the mission's outcome is unknown",
                }
            )
            self._store(info, worker=m.worker, adapter=m.adapter)

    def close(self) -> None:
        with self._lock:
            self._lease.release()
            self._led = False

    # -- sending ---------------------------------------------------------------------------------
    def drain(self) -> list[str]:
        """Send every queued row of the robot if this process dispatches it; returns the proposal ids."""
        if not self.lead():
            return []
        if not self.state.outbox_rows(self.robot_id, "queued"):
            return []  # a read first: the timer calls this every tick, writers stay free
        now = self._now()
        cutoff = now - self.wait_s
        self.state.fail_stale_queued(
            self.robot_id,
            cutoff,
            now,
            f"not sent within {self.wait_s:g} s of its acceptance; nothing was sent",
        )
        out = []
        for row in self.state.claim_queued(self.robot_id, self.worker, now, not_before=cutoff):
            try:
                self._send(row)
            except ToolError:
                pass  # recorded on the row
            out.append(row.proposal_id)
        return out

    def _send(self, row: OutboxRecord) -> MissionInfo:
        now = self._now()
        pid = row.proposal_id
        with self._lock:
            self._sending.add(pid)
        try:
            p = self._proposal(pid)
            if p.status != "accepted":
                raise RobotUnavailableError(f"proposal {pid} is {p.status}; nothing was sent")
            info = self.robot.start(p, now)
        except ToolError as exc:
            self.state.fail_sending(row.outbox_id, self._now(), exc.reason)
            raise
        finally:
            with self._lock:
                self._sending.discard(pid)
        self.sent += 1
        rec = self.state.complete_release(
            row.outbox_id,
            now=self._now(),
            mission=self._write(info),
            emit=self._proposal_event,
            event=None if self.mission_event is None else self.mission_event(info),
        )
        if rec is not None:
            self._released(rec)
        return info

    def release(self, proposal_id: str) -> MissionInfo:
        """The mission of an accepted proposal, sent once (see the module docstring)."""
        deadline = time.monotonic() + self.wait_s
        while True:
            if self.lead():
                claimed = self.state.claim_queued_one(proposal_id, self.worker, self._now())
                if claimed is not None:
                    return self._send(claimed)
            row = self.state.outbox(proposal_id)
            if row is None:
                raise RobotUnavailableError(f"proposal {proposal_id} was never queued; nothing was sent")
            if row.state == "sent":
                m = self.state.mission_of(proposal_id)
                if m is not None:
                    return MissionInfo.model_validate(m.body)
            if row.state == "failed":
                raise RobotUnavailableError(row.error or f"the release of {proposal_id} failed")
            if time.monotonic() >= deadline:
                why = f"no dispatcher sent proposal {proposal_id} within {self.wait_s:g} s; nothing was sent"
                if self.state.fail_queued_one(proposal_id, self._now(), why):
                    raise RobotUnavailableError(why)
                deadline = time.monotonic() + self.wait_s  # claimed meanwhile: wait for its outcome
            time.sleep(0.01)

    # -- missions --------------------------------------------------------------------------------
    def record(self, info: MissionInfo) -> bool:
        """Store a mission's state (called on every robot update in the dispatching process; the
        release itself records the mission it starts in its own transaction); False when it was not
        recorded (the release records it, the store refused it, or it was a late report)."""
        with self._lock:
            if info.proposal_id in self._sending:
                return False
        try:
            return self._store(info)
        except StoreRuntimeError as exc:  # a robot update must not fail because the store is down
            self.unrecorded += 1
            _log.warning("mission %s: state %s not recorded: %s", info.mission_id, info.status, exc.reason)
            return False

    def _write(
        self, info: MissionInfo, *, worker: str | None = None, adapter: str | None = None
    ) -> MissionWrite:
        return MissionWrite(
            proposal_id=info.proposal_id,
            mission_id=info.mission_id,
            robot_id=self.robot_id,
            adapter=adapter or self.adapter,
            worker=worker or self.worker,
            state=info.status,
            cause=info.cause,
            body=info.model_dump(mode="json"),
        )

    def _store(self, info: MissionInfo, *, worker: str | None = None, adapter: str | None = None) -> bool:
        event = None if self.mission_event is None else self.mission_event(info)
        return self.state.record_mission(
            self._write(info, worker=worker, adapter=adapter), self._now(), event=event
        )

    def mission(self, proposal: Proposal) -> MissionInfo:
        """A released proposal's mission: the robot's live record here, else the stored one. Mission
        ids count per process, so a live record with this id counts only when it is this proposal's
        (after a restart or a failover the new dispatcher's ``m1`` is another mission)."""
        if proposal.mission_id is not None:
            try:
                live = self.robot.mission(proposal.mission_id)
            except UnknownMissionError:
                pass
            else:
                if live.proposal_id == proposal.proposal_id:
                    return live
        m: MissionRecord | None = self.state.mission_of(proposal.proposal_id)
        if m is None:
            raise UnknownMissionError(f"proposal {proposal.proposal_id} has no mission", field="proposal_id")
        return MissionInfo.model_validate(m.body)

    def status(self, mission_id: str | None = None) -> tuple[RobotState, list[MissionInfo]]:
        """The robot's state and its missions (one by id, else the running one, else all, newest
        last). The dispatcher (or the one process of a SQLite store) answers from its gateway, the
        live record; another worker from the store's mission rows, which the dispatcher writes on
        every robot update: the pose is not among them (None here), and a mission id names the
        newest mission of that id (ids count per dispatcher, so after a failover one id can name two)."""
        if self.lead():
            state = self.robot.state()
            if mission_id is not None:
                return state, [self.robot.mission(mission_id)]
            return state, [
                self.robot.mission(state.mission_id)
            ] if state.mission_id else self.robot.missions()
        stored = self.stored()
        active = [m for m in stored if m.status in _ACTIVE]
        state = RobotState(
            pose=None,
            connected=True,  # another process holds the robot's lease: it is the one connected to it
            moving=bool(active),
            mission_id=active[-1].mission_id if active else None,
            max_speed_mps=self.robot.max_speed_mps,
            max_turn_rps=self.robot.max_turn_rps,
        )
        if mission_id is not None:
            named = [m for m in stored if m.mission_id == mission_id]
            if not named:
                raise UnknownMissionError(f"no mission {mission_id!r}", field="mission_id")
            return state, named[-1:]
        return state, active[-1:] or stored

    def stored(self) -> list[MissionInfo]:
        """The robot's missions as the store has them (the dispatcher writes every update), oldest first."""
        return [MissionInfo.model_validate(m.body) for m in self.state.missions(self.robot_id)]
