"""``/v1/sessions/{id}``: a session's state, and the headset's operator pose."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Request

from tools import ToolContext

from ._auth import require_role
from ._bounds import OperatorPose
from ._deps import PrincipalDep
from ._errors import NotFoundError
from ._sessions import SessionGuard
from ._settings import Role

router = APIRouter(tags=["sessions"])
SessionPath = Annotated[str, Path(min_length=1, max_length=200)]


@router.get("/v1/sessions/{session_id}")
def get_session(request: Request, principal: PrincipalDep, session_id: SessionPath) -> dict[str, Any]:
    """Your session's state: highlights, view target, operator pose, recent dialogue (another
    token's session is a 403; a session nobody opened is a 404)."""
    ctx: ToolContext = request.app.state.ctx
    sessions: SessionGuard = request.app.state.sessions
    if not sessions.check_read(principal, session_id) or not ctx.has_session(session_id):
        raise NotFoundError(f"no session {session_id!r}", field="session_id")
    s = ctx.session(session_id)
    with s.lock:
        return {
            "session_id": session_id,
            "highlights": list(s.highlights),
            "look_at": s.look_at,
            "look_at_object": s.look_at_object,
            "operator_pose": s.operator_pose.model_dump() if s.operator_pose else None,
            "history": [t.model_dump(mode="json") for t in list(s.history)[-50:]],
        }


@router.put("/v1/sessions/{session_id}/operator_pose")
def put_operator_pose(
    request: Request, principal: PrincipalDep, session_id: SessionPath, pose: OperatorPose
) -> dict[str, Any]:
    """The headset reports the operator's floor pose (used for 'left of ... from the operator')."""
    require_role(principal.role, Role.AGENT, Role.OPERATOR, action="report the operator pose")
    request.app.state.sessions.claim(principal, session_id)
    p2 = pose.to_pose()
    request.app.state.ctx.set_operator_pose(session_id, p2)
    return {"session_id": session_id, "operator_pose": p2.model_dump()}
