"""Bearer tokens -> roles, and what each role may do."""

from __future__ import annotations

from collections.abc import Mapping

from tools import ToolKind

from ._errors import AuthenticationError, PermissionDeniedError
from ._settings import Role

_TOOL_KINDS: dict[Role, frozenset[ToolKind]] = {
    Role.VIEWER: frozenset({ToolKind.READ}),
    Role.AGENT: frozenset({ToolKind.READ, ToolKind.SESSION, ToolKind.ROBOT}),
    Role.OPERATOR: frozenset({ToolKind.READ, ToolKind.SESSION, ToolKind.ROBOT}),
}


def role_from_header(authorization: str | None, tokens: Mapping[str, Role]) -> Role:
    """The role of an ``Authorization: Bearer <token>`` header; ``AuthenticationError`` otherwise."""
    if not authorization:
        raise AuthenticationError("missing bearer token: send 'Authorization: Bearer <token>'")
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise AuthenticationError("the Authorization header must be 'Bearer <token>'")
    role = tokens.get(token.strip())
    if role is None:
        raise AuthenticationError("unknown bearer token")
    return role


def require_tool(role: Role, name: str, kind: ToolKind) -> None:
    if kind not in _TOOL_KINDS[role]:
        raise PermissionDeniedError(
            f"role '{role.value}' may not call {kind.value} tool '{name}' (needs agent or operator)"
        )


def require_role(role: Role, *allowed: Role, action: str) -> None:
    if role not in allowed:
        names = " or ".join(r.value for r in allowed)
        raise PermissionDeniedError(f"role '{role.value}' may not {action}; only {names} may")
