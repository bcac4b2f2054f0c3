"""Sessions bound to the principal that opened them, with a per-principal cap and idle retention.

A session (``X-Session-Id`` on the tool routes and MCP, ``session_id`` in push-to-talk, the path of
``/v1/sessions/{id}``) belongs to the first principal that *writes* in it (a session or robot tool,
push-to-talk, an operator pose). Afterwards only that principal may use it: another token's read,
write, proposal listing, pose update or spoken "yes" there is a 403. A read in a session nobody
opened runs against a throw-away state and opens nothing, so reads never grow the server's state.
Operators may *read* every session's proposals and events (they accept proposals by id), never write
in another principal's session.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from tools import ToolContext, ToolKind

from ._auth import Principal
from ._errors import BadRequestError, PermissionDeniedError, TooManyError
from ._settings import Role

MAX_SESSION_ID = 200


def check_session_id(session_id: str, field: str = "X-Session-Id") -> str:
    if not session_id or len(session_id) > MAX_SESSION_ID:
        raise BadRequestError(f"{field} must be 1 to {MAX_SESSION_ID} characters", field=field)
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in session_id):
        raise BadRequestError(f"{field} contains control characters", field=field)
    return session_id


class SessionGuard:
    """Who owns which session; thread-safe."""

    def __init__(
        self,
        ctx: ToolContext,
        *,
        max_per_principal: int,
        idle_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.ctx = ctx
        self.max_per_principal = max_per_principal
        self.idle_s = idle_s
        self._clock = clock
        self._lock = threading.Lock()
        self._owner: dict[str, str] = {}
        self._used: dict[str, float] = {}
        self._held: dict[str, set[str]] = {}
        self.on_drop: list[Callable[[str], None]] = []
        ctx.owner_of = self._held_owner  # stored with the session, so another worker or a restart knows it

    def _held_owner(self, session_id: str) -> str | None:
        with self._lock:
            return self._owner.get(session_id)

    def owner(self, session_id: str) -> str | None:
        with self._lock:
            return self._known_owner(session_id)

    def _known_owner(self, session_id: str) -> str | None:
        """The owner held here, else the one the store recorded (another worker, an earlier run);
        call with ``self._lock`` held."""
        owner = self._owner.get(session_id)
        if owner is None and self.ctx.has_session(session_id):
            owner = self.ctx.session(session_id, create=False).owner
            if owner is not None:
                self._owner[session_id] = owner
                self._held.setdefault(owner, set()).add(session_id)
                self._used[session_id] = self._clock()
        return owner

    def held(self, principal: Principal) -> int:
        with self._lock:
            return len(self._held.get(principal.id, ()))

    def claim(self, principal: Principal, session_id: str, field: str = "session_id") -> None:
        """For a write: the session becomes ``principal``'s if nobody holds it (within the cap);
        ``PermissionDeniedError`` when another principal does, ``TooManyError`` at the cap."""
        with self._lock:
            owner = self._known_owner(session_id)
            if owner is None:
                mine = self._held.setdefault(principal.id, set())
                if len(mine) >= self.max_per_principal:
                    raise TooManyError(
                        f"this token already holds {len(mine)} sessions (the limit); reuse one or let one "
                        f"idle out ({self.idle_s:.0f} s)",
                        field=field,
                    )
                self._owner[session_id] = principal.id
                mine.add(session_id)
            elif owner != principal.id:
                raise _not_yours(session_id, field)
            self._used[session_id] = self._clock()

    def release(self, principal: Principal, session_id: str) -> None:
        """Undo a ``claim`` that opened the session for a request that was then refused."""
        with self._lock:
            if self._owner.get(session_id) == principal.id:
                del self._owner[session_id]
                self._used.pop(session_id, None)
                self._held.get(principal.id, set()).discard(session_id)

    def check_read(
        self, principal: Principal, session_id: str, *, operator_may: bool = False, field: str = "session_id"
    ) -> bool:
        """For a read: True when the session exists (it is ``principal``'s); False when nobody holds it;
        ``PermissionDeniedError`` when another principal does (unless ``operator_may`` and an operator)."""
        with self._lock:
            owner = self._known_owner(session_id)
            if owner is None:
                return False
            if owner != principal.id and not (operator_may and principal.role is Role.OPERATOR):
                raise _not_yours(session_id, field)
            if owner == principal.id:
                self._used[session_id] = self._clock()
            return True

    def admit_tool(
        self, principal: Principal, session_id: str, kind: ToolKind, field: str = "X-Session-Id"
    ) -> bool:
        """Before a tool call in ``session_id``: claim it for a session / robot tool, check it for a read.
        Returns whether the call may create the session's state."""
        if kind is ToolKind.READ:
            return self.check_read(principal, session_id, field=field)
        self.claim(principal, session_id, field=field)
        return True

    def may_see(self, principal: Principal, session_id: str | None) -> bool:
        """Whether an event of ``session_id`` (None: global) goes to ``principal``'s stream."""
        if session_id is None or principal.role is Role.OPERATOR:
            return True
        with self._lock:
            return self._known_owner(session_id) == principal.id

    def prune(self, busy: Callable[[str], bool] | None = None) -> list[str]:
        """Drop sessions idle for ``idle_s`` (``busy(session_id)`` True keeps one: a pending proposal)."""
        now = self._clock()
        with self._lock:
            idle = [s for s, t in self._used.items() if now - t >= self.idle_s]
        dropped = []
        for sid in idle:
            if busy is not None and busy(sid):
                continue
            with self._lock:
                owner = self._owner.pop(sid, None)
                self._used.pop(sid, None)
                if owner is not None:
                    self._held.get(owner, set()).discard(sid)
            self.ctx.drop_session(sid)
            for hook in self.on_drop:
                hook(sid)
            dropped.append(sid)
        return dropped


def _not_yours(session_id: str, field: str) -> PermissionDeniedError:
    return PermissionDeniedError(
        f"session {session_id!r} belongs to another token; use your own session id", field=field
    )
