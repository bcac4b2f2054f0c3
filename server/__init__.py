"""CognitiveReality server: the tools over HTTP/JSON (FastAPI) and MCP (streamable HTTP and stdio)."""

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
