"""CognitiveReality server: the tools over HTTP/JSON (FastAPI) and MCP (streamable HTTP and stdio).

Exports are loaded on first use (PEP 562), so ``cogreal`` (``server.cli``) starts without importing
FastAPI, the tools or the router for subcommands that do not need them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ._app import create_app
    from ._auth import require_role, require_tool, role_from_header
    from ._errors import (
        AuthenticationError,
        BadRequestError,
        PayloadTooLargeError,
        PermissionDeniedError,
        ServerError,
    )
    from ._mcp import RegistryMCPServer
    from ._settings import DEV_TOKENS, Role, ServerSettings

_EXPORTS: dict[str, str] = {
    "create_app": "._app",
    "require_role": "._auth",
    "require_tool": "._auth",
    "role_from_header": "._auth",
    "AuthenticationError": "._errors",
    "BadRequestError": "._errors",
    "PayloadTooLargeError": "._errors",
    "PermissionDeniedError": "._errors",
    "ServerError": "._errors",
    "RegistryMCPServer": "._mcp",
    "DEV_TOKENS": "._settings",
    "Role": "._settings",
    "ServerSettings": "._settings",
}

__all__ = [
    "DEV_TOKENS",
    "AuthenticationError",
    "BadRequestError",
    "PayloadTooLargeError",
    "PermissionDeniedError",
    "RegistryMCPServer",
    "Role",
    "ServerError",
    "ServerSettings",
    "create_app",
    "require_role",
    "require_tool",
    "role_from_header",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'server' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value
