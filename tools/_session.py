"""One operator session's state and its dialogue history (shared by every client naming it)."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from ._types import Pose2D


class DialogueTurn(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    role: Literal["operator", "agent", "tool"]
    text: str
    timestamp: float
    tool: str | None = None
    arguments: dict[str, Any] | None = None
    ok: bool | None = None


class SessionState:
    """One operator session: shared by every client (headset, browser, agent) that names it."""

    def __init__(self, session_id: str, history_limit: int) -> None:
        self.session_id = session_id
        self.highlights: list[int] = []
        self.look_at: list[float] | None = None
        self.look_at_object: int | None = None
        self.operator_pose: Pose2D | None = None
        self.history: deque[DialogueTurn] = deque(maxlen=history_limit)
        self.owner: str | None = None  # the principal that opened it (set by the server)
        self.stored_version = 0  # the store row's row_version this copy was loaded from or saved as
        self.lock = threading.RLock()

    def add_turn(self, turn: DialogueTurn) -> None:
        with self.lock:
            self.history.append(turn)

    def to_body(self) -> dict[str, Any]:
        """What the store keeps of the session (``agent_session.body_json``)."""
        with self.lock:
            return {
                "highlights": list(self.highlights),
                "look_at": self.look_at,
                "look_at_object": self.look_at_object,
                "operator_pose": None if self.operator_pose is None else self.operator_pose.model_dump(),
                "history": [t.model_dump(mode="json") for t in self.history],
            }

    @classmethod
    def from_body(cls, session_id: str, history_limit: int, body: dict[str, Any]) -> SessionState:
        s = cls(session_id, history_limit)
        s.highlights = [int(i) for i in body.get("highlights", [])]
        s.look_at = body.get("look_at")
        s.look_at_object = body.get("look_at_object")
        pose = body.get("operator_pose")
        s.operator_pose = None if pose is None else Pose2D.model_validate(pose)
        for t in body.get("history", []):
            s.history.append(DialogueTurn.model_validate(t))
        return s
