"""``DurableEventBus``: events in the store (``agent_event``), fanned out to every worker's subscribers.

The store is the source of truth: ``publish`` inserts the event (the database hands out the global
``seq``; on PostgreSQL ``NOTIFY`` in the same transaction) and does not call anyone. Each process runs
one feed thread that reads the rows after the last one it delivered and calls the local subscribers
(SSE streams, the MCP hub) in ``seq`` order, each event once: on PostgreSQL it blocks in ``LISTEN``
and wakes at the notification (any worker's publish), with a slow poll as a fallback should a
notification be lost with its connection; on SQLite it polls every ``poll_s`` and a publish in this
process wakes it at once. ``since`` (``Last-Event-ID`` / ``?since=``) reads the table, so a resume
works after a restart and on another worker. Retention: the newest ``keep`` events and at most
``max_bytes`` of bodies, pruned every ``prune_every`` publishes of this process.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from scene_model import (
    AgentStateStore,
    EventListener,
    EventLog,
    EventRecord,
    SceneStoreAPI,
    StoreRuntimeError,
)

from ._config import ToolConfig
from ._context import ToolContext
from ._dispatch import agent_state_for
from ._events import Clock, Event, EventType, Subscribers, WallClock
from ._robot import RobotGateway

log = logging.getLogger(__name__)


def _event(r: EventRecord) -> Event:
    return Event.model_validate(
        {"seq": r.seq, "type": r.type, "session_id": r.session_id, "timestamp": r.timestamp, "data": r.data}
    )


class DurableEventBus:
    """The ``EventSource`` of a server: one per process, over the store's ``EventLog``."""

    def __init__(
        self,
        events: EventLog,
        clock: Clock,
        *,
        keep: int = 10_000,
        max_bytes: int | None = None,
        poll_s: float = 0.05,
        fallback_s: float = 0.5,
        prune_every: int = 64,
    ) -> None:
        self._log = events
        self._clock = clock
        self._keep = keep
        self._max_bytes = max_bytes
        self._poll_s = poll_s
        self._fallback_s = fallback_s
        self._prune_every = prune_every
        self._lock = threading.Lock()
        self._subscribers = Subscribers()
        self._published = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.delivered = 0  # events this process's feed has handed to its subscribers
        self._last = events.bounds()[1] or 0  # live subscribers get what comes after now
        events.watch(self._appended)  # this process's commits, publishes and state changes alike
        self._thread = threading.Thread(target=self._feed, name="event-feed", daemon=True)
        self._thread.start()

    # -- publishing -----------------------------------------------------------------------------
    def publish(
        self,
        type_: EventType,
        data: dict[str, object],
        session_id: str | None = None,
        *,
        key: str | None = None,
    ) -> Event:
        now = self._clock.now()
        seq, _ = self._log.append(type_, data, session_id=session_id, timestamp=now, dedupe=key)
        return Event(seq=seq, type=type_, session_id=session_id, timestamp=now, data=data)

    def _appended(self, n: int) -> None:
        """After a commit of this process that wrote ``n`` events: wake the feed, prune now and then."""
        self._wake.set()
        with self._lock:
            before = self._published
            self._published += n
            due = before // self._prune_every != self._published // self._prune_every
        if due:
            self.prune()

    def writes_to(self, state: AgentStateStore) -> bool:
        return self._log.state is state

    def prune(self) -> int:
        try:
            return self._log.prune(self._keep, self._max_bytes)
        except StoreRuntimeError as exc:  # the next prune retries; publishing goes on
            log.warning("event retention: %s", exc)
            return 0

    def limit_bytes(self, max_bytes: int | None) -> None:
        self._max_bytes = max_bytes
        self.prune()

    @property
    def buffered_bytes(self) -> int:
        return self._log.bounds()[2]

    # -- reading --------------------------------------------------------------------------------
    def since(self, seq: int) -> list[Event]:
        return [_event(r) for r in self._log.since(seq, limit=self._keep)]

    def oldest_seq(self) -> int | None:
        return self._log.bounds()[0]

    def last_key(self, prefix: str) -> str | None:
        return self._log.last_key(prefix)

    def subscribe(self, callback: Callable[[Event], None]) -> int:
        """Call ``callback(event)`` for each new event of any worker (from the feed thread)."""
        return self._subscribers.add(callback)

    def unsubscribe(self, handle: int) -> None:
        self._subscribers.remove(handle)

    # -- the feed -------------------------------------------------------------------------------
    def _feed(self) -> None:
        listener: EventListener | None = None
        while not self._stop.is_set():
            try:
                if listener is None and self._log.backend == "postgresql":
                    listener = self._log.listener()
                rows = self._log.since(self._last, limit=1000)
                for r in rows:
                    self._deliver(_event(r))
                    self._last = r.seq
                if len(rows) == 1000:
                    continue  # more are waiting
                if listener is not None:
                    listener.wait(self._fallback_s)
                else:
                    self._wake.wait(self._poll_s)
                    self._wake.clear()
            except Exception as exc:  # the store is away: retry; the seq says where we were
                log.warning("event feed: %s", exc)
                if listener is not None:
                    listener.close()
                    listener = None
                self._stop.wait(1.0)
        if listener is not None:
            listener.close()

    def _deliver(self, event: Event) -> None:
        for callback in self._subscribers.now():
            try:
                callback(event)
            except Exception:  # one broken subscriber must not stop the feed for the others
                log.exception("event subscriber failed on seq %d", event.seq)
        self.delivered += 1

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=self._fallback_s + 2.0)
        self._subscribers.clear()


def server_context(
    store: SceneStoreAPI,
    config: ToolConfig | None = None,
    *,
    robot: RobotGateway | None = None,
    replay_bytes: int | None = None,
) -> ToolContext:
    """A server's ``ToolContext``: wall clock, the agent state and the durable event log in
    ``store``'s database (every worker on one store shares them)."""
    state = agent_state_for(store)
    clock = WallClock()
    bus = DurableEventBus(state.event_log(), clock, max_bytes=replay_bytes)
    return ToolContext(store, config, robot=robot, clock=clock, state=state, events=bus)
