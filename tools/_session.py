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
        self.lock = threading.RLock()

    def add_turn(self, turn: DialogueTurn) -> None:
        with self.lock:
            self.history.append(turn)
