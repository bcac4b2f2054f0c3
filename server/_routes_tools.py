"""``GET /v1/tools`` and ``POST /v1/tools/<name>`` (one route per registered tool, with its generated
schemas in the OpenAPI document), plus the plain-ASGI fast path that answers the same calls.

Every route reads its state from ``app.state`` (``ctx``, ``settings``, ``sessions``, ``tool_pool``).
"""

from __future__ import annotations

import asyncio
import functools
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel
from starlette.datastructures import State
from starlette.types import ASGIApp, Receive, Scope, Send

from tools import ToolKind, execute, get_registry, validate_arguments
from tools._search import Embedder

from ._auth import Principal, principal_from_header, require_tool
from ._deps import RoleDep, request_principal_session
from ._errors import PayloadTooLargeError
from ._limits import json_body
from ._sessions import check_session_id
from ._settings import ServerSettings

REF_TEMPLATE = "#/components/schemas/{model}"
ERROR_REF = {"$ref": "#/components/schemas/ErrorBody"}

router = APIRouter(tags=["tools"])


def _runs_inline(name: str, settings: ServerSettings) -> bool:
    """Short tool calls run on the event loop: a thread hop costs more than they do (GIL hand-offs).

    Calls that can wait on the network or load a model run in the thread pool."""
    if not settings.inline_tools or name == "answer_visual_question":
        return False
    if name == "find_objects" and settings.tools.search.embeddings:
        return Embedder.loaded()
    return True


async def run_tool(state: State, name: str, body: bytes, principal: Principal, session_id: str) -> bytes:
    """One tool call from its raw body: role check, body limit, JSON, session, then the call."""
    settings: ServerSettings = state.settings
    spec = get_registry().get(name)
    if spec is not None:
        require_tool(principal.role, name, spec.kind)
    if len(body) > settings.max_body_bytes:
        raise PayloadTooLargeError(
            f"request body of {len(body)} bytes exceeds {settings.max_body_bytes} bytes", field="body"
        )
    arguments = json_body(body) if body.strip() else {}
    create = True
    if spec is not None:
        if spec.kind is not ToolKind.READ:
            validate_arguments(name, arguments)  # a bad call claims no session
        create = state.sessions.admit_tool(principal, session_id, spec.kind)
    call = functools.partial(execute, state.ctx, name, arguments, session_id, create_session=create)
    if _runs_inline(name, settings):
        result = call()
    else:
        result = await asyncio.get_running_loop().run_in_executor(state.tool_pool, call)
    return result.model_dump_json().encode()


async def _call_tool(name: str, request: Request) -> Response:
    principal, session = request_principal_session(request)
    content = await run_tool(request.app.state, name, await request.body(), principal, session)
    return Response(content=content, media_type="application/json")


def _model_schema(model: type[BaseModel], components: dict[str, Any], mode: str) -> dict[str, Any]:
    schema = model.model_json_schema(ref_template=REF_TEMPLATE, mode=mode)  # type: ignore[arg-type]
    for name, sub in schema.pop("$defs", {}).items():
        components[name] = sub
    return schema


def tool_components() -> dict[str, Any]:
    """The argument and result models' shared definitions, for the OpenAPI ``components``."""
    components: dict[str, Any] = {}
    for spec in get_registry().values():
        _model_schema(spec.args_model, components, "validation")
        _model_schema(spec.result_model, components, "serialization")
    return components


@router.get("/v1/tools")
def list_tools(role: RoleDep) -> list[dict[str, Any]]:
    """Every tool: name, kind, description, annotations, input and output JSON Schemas."""
    return [spec.describe() for spec in get_registry().values()]


def _make_route(tool_name: str) -> Callable[[Request], Awaitable[Response]]:
    async def route(request: Request) -> Response:
        return await _call_tool(tool_name, request)

    route.__name__ = f"tool_{tool_name}"
    return route


_SESSION_HEADER = {
    "name": "X-Session-Id",
    "in": "header",
    "required": False,
    "schema": {"type": "string", "minLength": 1, "maxLength": 200, "default": "default"},
    "description": "the operator session (highlights, proposals, history are per session)",
}

for _name, _spec in get_registry().items():
    _scratch: dict[str, Any] = {}
    router.post(
        f"/v1/tools/{_name}",
        summary=_name,
        description=_spec.description,
        openapi_extra={
            "parameters": [_SESSION_HEADER],
            "requestBody": {
                "required": False,
                "content": {
                    "application/json": {"schema": _model_schema(_spec.args_model, _scratch, "validation")}
                },
            },
            "responses": {
                "200": {
                    "description": "the tool's result",
                    "content": {
                        "application/json": {
                            "schema": _model_schema(_spec.result_model, _scratch, "serialization")
                        }
                    },
                },
                "4XX": {"description": "typed error", "content": {"application/json": {"schema": ERROR_REF}}},
            },
        },
    )(_make_route(_name))


@router.post("/v1/tools/{name}", include_in_schema=False)
async def unknown_tool(name: str, request: Request) -> Response:
    return await _call_tool(name, request)


class ToolFastPath:
    """``POST /v1/tools/<registered tool>`` answered in plain ASGI, before FastAPI's routing.

    The same steps, checks and answers as the FastAPI route of that tool (which stays for the
    OpenAPI schema and answers every other request): bearer token, session header, role, body
    limit, JSON, then the call. Skipping the router, the request object and the response class
    saves about half of the server's per-call overhead on this hot path."""

    def __init__(self, app: ASGIApp, state: State,
                 error_payload: Callable[[Exception, Scope], JSONResponse | None]) -> None:  # fmt: skip
        self.app = app
        self.state = state
        self.error_payload = error_payload
        self.names = frozenset(get_registry())

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        name = path[10:] if path.startswith("/v1/tools/") else ""
        if scope.get("method") != "POST" or name not in self.names:
            await self.app(scope, receive, send)
            return
        auth: str | None = None
        session: str | None = None
        for k, v in scope.get("headers", ()):
            if k == b"authorization":
                auth = v.decode("latin-1")
            elif k == b"x-session-id":
                session = v.decode("latin-1")
        try:
            principal = principal_from_header(auth, self.state.settings.tokens)
            session = check_session_id(session or "default")
            chunks: list[bytes] = []
            while True:
                message = await receive()
                if message["type"] == "http.disconnect":
                    return
                chunks.append(message.get("body", b""))
                if not message.get("more_body", False):
                    break
            content = await run_tool(self.state, name, b"".join(chunks), principal, session)
        except Exception as exc:
            resp = self.error_payload(exc, scope)
            if resp is None:
                raise
            await resp(scope, receive, send)
            return
        await send(
            {
                "type": "http.response.start",
                "status": 200,
                "headers": [
                    (b"content-length", str(len(content)).encode()),
                    (b"content-type", b"application/json"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": content})
