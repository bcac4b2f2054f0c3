"""Bearer tokens -> principals (who) and roles (what), and what each role may do.

``require_tool`` is THE role -> tool-kind rule: the REST tool routes, MCP and push-to-talk all call it
(push-to-talk through the ``authorize`` hook of ``router.Agent.handle``), so one token gets the same
answer on every face.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from tools import ToolKind

from ._errors import AuthenticationError, PermissionDeniedError
from ._exposure import principal_id
from ._settings import Role

_TOOL_KINDS: dict[Role, frozenset[ToolKind]] = {
    Role.VIEWER: frozenset({ToolKind.READ}),
    Role.AGENT: frozenset({ToolKind.READ, ToolKind.SESSION, ToolKind.ROBOT}),
    Role.OPERATOR: frozenset({ToolKind.READ, ToolKind.SESSION, ToolKind.ROBOT}),
}


@dataclass(frozen=True, slots=True)
class Principal:
    """The caller behind a bearer token: a stable id (a hash of the token, never the token) and its role.

    Sessions, MCP sessions and event streams are bound to ``id``: two tokens with the same role are
    two principals."""

    id: str
    role: Role


def principal_from_header(authorization: str | None, tokens: Mapping[str, Role]) -> Principal:
    """The principal of an ``Authorization: Bearer <token>`` header; ``AuthenticationError`` otherwise."""
    if not authorization:
        raise AuthenticationError("missing bearer token: send 'Authorization: Bearer <token>'")
    scheme, _, token = authorization.partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        raise AuthenticationError("the Authorization header must be 'Bearer <token>'")
    role = tokens.get(token)
    if role is None:
        raise AuthenticationError("unknown bearer token")
    return Principal(id=principal_id(token), role=role)


def role_from_header(authorization: str | None, tokens: Mapping[str, Role]) -> Role:
    """The role of an ``Authorization: Bearer <token>`` header; ``AuthenticationError`` otherwise."""
    return principal_from_header(authorization, tokens).role


def may_call(role: Role, kind: ToolKind) -> bool:
    """Whether ``role`` may call a tool of ``kind`` (the one rule every face applies)."""
    return kind in _TOOL_KINDS[role]


def require_tool(role: Role, name: str, kind: ToolKind) -> None:
    """``PermissionDeniedError`` (403, naming the tool) unless ``role`` may call tool ``name`` of ``kind``."""
    if not may_call(role, kind):
        raise PermissionDeniedError(
            f"role '{role.value}' may not call {kind.value} tool '{name}' (needs agent or operator)",
            field="tool",
        )


def require_role(role: Role, *allowed: Role, action: str) -> None:
    if role not in allowed:
        names = " or ".join(r.value for r in allowed)
        raise PermissionDeniedError(f"role '{role.value}' may not {action}; only {names} may")
