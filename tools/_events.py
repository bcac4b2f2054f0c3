"""Session events (new scene versions, highlights, proposals, mission updates) and the clock."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Literal, Protocol

from pydantic import BaseModel, ConfigDict

from scene_model import AgentStateStore

EventType = Literal[
    "scene_version", "highlights", "viewpoint", "memory", "proposal", "mission", "robot", "cancel_request"
]


class Event(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    seq: int
    type: EventType
    session_id: str | None
    timestamp: float
    data: dict[str, object]

    def concerns_scene(self, scene_id: str) -> bool:
        """False for an event about another scene of the store (a ``scene_version`` names its scene):
        a server streams its own scene's versions only, though every scene's land in one log."""
        named = self.data.get("scene_id")
        return named is None or named == scene_id


class EventSource(Protocol):
    """What the tools, the SSE streams and the MCP hub use: ``EventBus`` (one process, memory) or
    ``DurableEventBus`` (the store's ``agent_event`` table, shared by every worker)."""

    def publish(
        self,
        type_: EventType,
        data: dict[str, object],
        session_id: str | None = None,
        *,
        key: str | None = None,
    ) -> Event: ...

    def subscribe(self, callback: Callable[[Event], None]) -> int: ...

    def unsubscribe(self, handle: int) -> None: ...

    def since(self, seq: int) -> list[Event]: ...

    def oldest_seq(self) -> int | None: ...

    def last_key(self, prefix: str) -> str | None:
        """The de-duplication key starting with ``prefix`` of the newest event that has one."""
        ...

    def writes_to(self, state: AgentStateStore) -> bool:
        """Whether the events are rows of ``state``'s event log: then a state change writes the event
        that reports it in its own transaction (``scene_model.EventDraft``) instead of publishing."""
        ...

    def limit_bytes(self, max_bytes: int | None) -> None: ...

    @property
    def buffered_bytes(self) -> int: ...

    def close(self) -> None: ...


class Subscribers:
    """A bus's callbacks (thread-safe): ``add`` returns the handle ``remove`` takes."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_handle: dict[int, Callable[[Event], None]] = {}
        self._next = 0

    def add(self, callback: Callable[[Event], None]) -> int:
        with self._lock:
            self._next += 1
            self._by_handle[self._next] = callback
            return self._next

    def remove(self, handle: int) -> None:
        with self._lock:
            self._by_handle.pop(handle, None)

    def now(self) -> list[Callable[[Event], None]]:
        with self._lock:
            return list(self._by_handle.values())

    def clear(self) -> None:
        with self._lock:
            self._by_handle.clear()


class EventBus:
    """Thread-safe fan-out of ``Event``s to subscribers, with a short replay buffer (one process:
    ``ToolContext(store)`` alone, tests, the sandbox). One process publishes a fact once, so nothing
    is de-duplicated here; the keys are kept for ``last_key``."""

    def __init__(self, clock: Clock, keep: int = 1000, max_bytes: int | None = None) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._seq = 0
        self._recent: deque[Event] = deque(maxlen=keep)
        self._keys: deque[str] = deque(maxlen=keep)
        self._sizes: deque[int] = deque()
        self._bytes = 0
        self._max_bytes = max_bytes
        self._subscribers = Subscribers()

    def publish(
        self,
        type_: EventType,
        data: dict[str, object],
        session_id: str | None = None,
        *,
        key: str | None = None,
    ) -> Event:
        with self._lock:
            if key is not None:
                self._keys.append(key)
            self._seq += 1
            event = Event(
                seq=self._seq, type=type_, session_id=session_id, timestamp=self._clock.now(), data=data
            )
            self._keep(event)
        for callback in self._subscribers.now():
            callback(event)
        return event

    def limit_bytes(self, max_bytes: int | None) -> None:
        """Bound the replay buffer by the JSON size of the events it keeps (besides their count)."""
        with self._lock:
            self._max_bytes = max_bytes
            self._trim()

    @property
    def buffered_bytes(self) -> int:
        with self._lock:
            return self._bytes if self._max_bytes is not None else 0

    def _keep(self, event: Event) -> None:
        if self._max_bytes is None:
            self._recent.append(event)
            return
        if len(self._recent) == self._recent.maxlen:  # the deque drops its oldest on append
            self._bytes -= self._sizes.popleft()
        size = len(event.model_dump_json())
        self._recent.append(event)
        self._sizes.append(size)
        self._bytes += size
        self._trim()

    def _trim(self) -> None:
        if self._max_bytes is None:
            return
        if len(self._sizes) != len(self._recent):  # limit switched on after events were kept
            self._sizes = deque(len(e.model_dump_json()) for e in self._recent)
            self._bytes = sum(self._sizes)
        while self._recent and self._bytes > self._max_bytes:
            self._recent.popleft()
            self._bytes -= self._sizes.popleft()

    def subscribe(self, callback: Callable[[Event], None]) -> int:
        """Call ``callback(event)`` for each new event (from the publishing thread); returns a handle."""
        return self._subscribers.add(callback)

    def unsubscribe(self, handle: int) -> None:
        self._subscribers.remove(handle)

    def since(self, seq: int) -> list[Event]:
        with self._lock:
            return [e for e in self._recent if e.seq > seq]

    def oldest_seq(self) -> int | None:
        with self._lock:
            return self._recent[0].seq if self._recent else None

    def writes_to(self, state: AgentStateStore) -> bool:
        del state
        return False

    def last_key(self, prefix: str) -> str | None:
        with self._lock:
            return next((k for k in reversed(self._keys) if k.startswith(prefix)), None)

    def close(self) -> None:
        self._subscribers.clear()


class Clock(Protocol):
    def now(self) -> float: ...


class SimClock:
    """A clock that only moves when told to: tests step it instead of sleeping."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = start
        self._lock = threading.Lock()

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        with self._lock:
            self._t += dt
            return self._t


class WallClock:
    def now(self) -> float:
        return time.time()
