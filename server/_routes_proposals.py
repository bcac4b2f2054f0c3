"""``/v1/proposals``: list and read proposals; the operator accepts or declines them (the gate)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel

from router import ConfirmationGate
from tools import Proposal, ToolContext

from ._auth import Principal, require_role
from ._deps import PrincipalDep, RoleDep
from ._errors import NotFoundError
from ._sessions import SessionGuard
from ._settings import Role, ServerSettings

router = APIRouter(tags=["proposals"])
ProposalPath = Annotated[str, Path(max_length=64)]


def _visible(request: Request, principal: Principal, p: Proposal) -> bool:
    sessions: SessionGuard = request.app.state.sessions
    return principal.role is Role.OPERATOR or sessions.owner(p.session_id) == principal.id


@router.get("/v1/proposals")
def list_proposals(
    request: Request,
    principal: PrincipalDep,
    session_id: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
    status: Annotated[
        Literal["pending", "accepted", "declined", "expired", "superseded"] | None, Query()
    ] = None,
    limit: Annotated[int | None, Query(ge=1, le=1000)] = None,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> JSONResponse:
    """Proposals you may see (operators: every session's; others: their own sessions'), newest
    first, one page (``limit`` at most ``page_limit``, default 100; header ``X-Total-Count``)."""
    ctx: ToolContext = request.app.state.ctx
    settings: ServerSettings = request.app.state.settings
    if session_id is not None:
        request.app.state.sessions.check_read(principal, session_id, operator_may=True)
    items = [
        p for p in ctx.proposals.list(session_id=session_id, status=status) if _visible(request, principal, p)
    ]
    items.sort(key=lambda p: p.created_at, reverse=True)
    n = min(limit or settings.page_limit, settings.page_limit)
    page = items[offset : offset + n]
    return JSONResponse(
        content=[p.model_dump(mode="json") for p in page], headers={"X-Total-Count": str(len(items))}
    )


@router.get("/v1/proposals/{proposal_id}")
def get_proposal(request: Request, principal: PrincipalDep, proposal_id: ProposalPath) -> dict[str, Any]:
    p = request.app.state.ctx.proposals.get(proposal_id)
    if not _visible(request, principal, p):
        raise NotFoundError(f"no proposal {proposal_id!r}", field="proposal_id")
    data: dict[str, Any] = p.model_dump(mode="json")
    return data


def _outcome(outcome: BaseModel) -> JSONResponse:
    data = outcome.model_dump(mode="json")
    status = 200 if data["status"] in ("executed", "duplicate", "declined") else 409
    return JSONResponse(status_code=status, content=data)


@router.post("/v1/proposals/{proposal_id}/accept")
def accept_proposal(request: Request, role: RoleDep, proposal_id: ProposalPath) -> JSONResponse:
    """Operator only: re-validate on the newest Scene Model and release the goal to the robot once."""
    require_role(role, Role.OPERATOR, action="accept a proposal")
    gate: ConfirmationGate = request.app.state.gate
    return _outcome(gate.accept(proposal_id, role=role.value))


@router.post("/v1/proposals/{proposal_id}/decline")
def decline_proposal(request: Request, role: RoleDep, proposal_id: ProposalPath) -> JSONResponse:
    """Operator only: drop the proposal; nothing is sent."""
    require_role(role, Role.OPERATOR, action="decline a proposal")
    gate: ConfirmationGate = request.app.state.gate
    return _outcome(gate.decline(proposal_id, role=role.value))
