"""Our exceptions as HTTP answers, by type: each carries its ``http_status`` and ``to_payload()``.

``tools.ToolError`` / ``ToolRuntimeError``, ``router.RouterError`` and ``server.ServerError`` answer with
their own status and body; ``router.RouterRuntimeError`` (a developer fault) is a 500 whose trace goes
to the log. Starlette's HTTP errors and FastAPI's request validation get the same body shape.
"""

from __future__ import annotations

import json
import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import Scope

from router import RouterError, RouterRuntimeError
from tools import ToolError, ToolRuntimeError

from ._errors import ServerError
from ._mcp_discovery import www_authenticate

log = logging.getLogger("server")

ERROR_BODY_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "error": {"type": "string"},
        "message": {"type": "string"},
        "field": {"type": ["string", "null"]},
        "issues": {"type": "array", "items": {"type": "object"}},
    },
    "required": ["error", "message"],
}


def payload_response(
    status: int, payload: dict[str, Any], headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse(status_code=status, content=payload, headers=headers)


def error_response(exc: Exception, scope: Scope | None = None) -> JSONResponse | None:
    """The typed answer of one of our exceptions, by type (None: not ours, a plain 500)."""
    if isinstance(exc, RouterRuntimeError):  # a developer fault: 500, and the trace in the log
        log.error("router fault: %s", exc, exc_info=exc)
        return payload_response(exc.http_status, exc.to_payload())
    if isinstance(exc, ServerError):
        headers = www_authenticate(scope) if exc.http_status == 401 else None
        return payload_response(exc.http_status, exc.to_payload(), headers)
    if isinstance(exc, ToolError | ToolRuntimeError | RouterError):
        return payload_response(exc.http_status, exc.to_payload())
    return None


async def _typed_error(request: Request, exc: Exception) -> JSONResponse:
    resp = error_response(exc, request.scope)
    assert resp is not None
    return resp


async def _http_error(_r: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    codes = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 413: "payload_too_large"}
    detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
    body: dict[str, Any] = {
        "error": codes.get(exc.status_code, "http_error"),
        "message": detail,
        "field": None,
        "issues": [],
    }
    return payload_response(exc.status_code, body, dict(exc.headers) if exc.headers else None)


async def _validation(_r: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    issues = [
        {
            "field": ".".join(str(p) for p in (e["loc"][1:] if e["loc"][:1] == ("body",) else e["loc"]))
            or "body",
            "reason": e["msg"],
            "type": e["type"],
        }
        for e in exc.errors()
    ]
    first = issues[0]["field"] if issues else None
    msg = "; ".join(f"{i['field']}: {i['reason']}" for i in issues)
    return payload_response(
        422, {"error": "invalid_request", "message": msg, "field": first, "issues": issues}
    )


def install_error_handlers(app: FastAPI) -> None:
    for exc_type in (ToolError, ToolRuntimeError, ServerError, RouterError):
        app.add_exception_handler(exc_type, _typed_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _validation)
