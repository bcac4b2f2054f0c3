"""Request dependencies shared by the route modules: the caller's principal and role (bearer token),
read against ``app.state.settings``."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from ._auth import Principal, principal_from_header
from ._sessions import check_session_id
from ._settings import Role


async def principal_dep(request: Request, authorization: Annotated[str | None, Header()] = None) -> Principal:
    return principal_from_header(authorization, request.app.state.settings.tokens)


async def role_dep(principal: Annotated[Principal, Depends(principal_dep)]) -> Role:
    return principal.role


RoleDep = Annotated[Role, Depends(role_dep)]
PrincipalDep = Annotated[Principal, Depends(principal_dep)]


def request_principal_session(request: Request) -> tuple[Principal, str]:
    """Principal and session from the headers (plain parsing: the tool routes are the hot path)."""
    principal = principal_from_header(request.headers.get("authorization"), request.app.state.settings.tokens)
    return principal, check_session_id(request.headers.get("x-session-id") or "default")
