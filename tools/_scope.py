"""What one tool call sees: the context, its session, and one scene version read once."""

from __future__ import annotations

from ._context import ToolContext
from ._session import SessionState
from ._view import SceneView


class CallScope:
    """What one tool call sees: the context, its session, and ONE scene version read once."""

    def __init__(self, ctx: ToolContext, session_id: str, *, create_session: bool = True) -> None:
        self.ctx = ctx
        self.session_id = session_id
        self.session: SessionState = ctx.session(session_id, create=create_session)
        self._view: SceneView | None = None

    @property
    def view(self) -> SceneView:
        if self._view is None:
            self._view = self.ctx.view()
        return self._view
