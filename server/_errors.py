"""The error tree of ``server``: authentication / authorization failures and HTTP-level refusals.

Tool errors (``tools.ToolError``) keep their own codes and map to their ``http_status``.
"""

from __future__ import annotations

from typing import Any, ClassVar


class ServerError(Exception):
    code: ClassVar[str] = "server_error"
    http_status: ClassVar[int] = 400

    def __init__(self, reason: str, *, field: str | None = None) -> None:
        self.reason = reason
        self.field = field
        super().__init__(reason)

    def to_payload(self) -> dict[str, Any]:
        return {"error": self.code, "message": self.reason, "field": self.field, "issues": []}


class AuthenticationError(ServerError):
    """No bearer token, or one that is not configured."""

    code = "unauthenticated"
    http_status = 401


class PermissionDeniedError(ServerError):
    """The token's role may not do this."""

    code = "forbidden"
    http_status = 403


class PayloadTooLargeError(ServerError):
    code = "payload_too_large"
    http_status = 413


class BadRequestError(ServerError):
    code = "bad_request"
    http_status = 400
