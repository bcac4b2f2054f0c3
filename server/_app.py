"""The FastAPI app: tools over HTTP/JSON, the Scene Model, proposals, server-sent events, and MCP at /mcp."""

import asyncio
import concurrent.futures
import contextlib
import functools
import json
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Annotated, Any, Literal

import anyio.to_thread
from fastapi import Depends, FastAPI, Header, Path, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response, StreamingResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Receive, Scope, Send

from scene_model import SceneStoreAPI, open_store
from tools import (
    Proposal,
    ToolContext,
    ToolError,
    ToolKind,
    ToolRuntimeError,
    WallClock,
    agent_state_for,
    execute,
    get_registry,
    validate_arguments,
)

from ._auth import Principal, principal_from_header, require_role, require_tool
from ._bounds import OperatorPose
from ._errors import BadRequestError, NotFoundError, PayloadTooLargeError, ServerError
from ._hostcheck import HostOriginGuard, HostPolicy, transport_security
from ._limits import BodyLimit, json_body
from ._mcp import RegistryMCPServer, http_principal, http_role_resolver
from ._mcp_discovery import protected_resource_metadata, www_authenticate
from ._mcpguard import MCPGuard
from ._retention import Retention
from ._sessions import SessionGuard, check_session_id
from ._settings import Role, ServerSettings, check_exposure
from ._streams import EventStreams

log = logging.getLogger(__name__)
REF_TEMPLATE = "#/components/schemas/{model}"
API_TITLE = "CognitiveReality tool server"


def _payload_response(
    status: int, payload: dict[str, Any], headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse(status_code=status, content=payload, headers=headers)


class _ToolFastPath:
    """``POST /v1/tools/<registered tool>`` answered in plain ASGI, before FastAPI's routing.

    The same steps, checks and answers as the FastAPI route of that tool (which stays for the
    OpenAPI schema and answers every other request): bearer token, session header, role, body
    limit, JSON, then the call. Skipping the router, the request object and the response class
    saves about half of the server's per-call overhead on this hot path."""

    def __init__(self, app: ASGIApp, call: Callable[[str, bytes, Principal, str], Awaitable[bytes]],
                 settings: ServerSettings, error_payload: Callable[[Exception, Scope], JSONResponse | None]) -> None:  # fmt: skip
        self.app = app
        self.call = call
        self.settings = settings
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
            principal = principal_from_header(auth, self.settings.tokens)
            session = check_session_id(session or "default")
            chunks: list[bytes] = []
            while True:
                message = await receive()
                if message["type"] == "http.disconnect":
                    return
                chunks.append(message.get("body", b""))
                if not message.get("more_body", False):
                    break
            content = await self.call(name, b"".join(chunks), principal, session)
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


def _runs_inline(name: str, settings: ServerSettings) -> bool:
    """Short tool calls run on the event loop: a thread hop costs more than they do (GIL hand-offs).

    Calls that can wait on the network or load a model run in the thread pool."""
    if not settings.inline_tools or name == "answer_visual_question":
        return False
    if name == "find_objects" and settings.tools.search.embeddings:
        from tools._search import Embedder

        return Embedder.loaded()
    return True


def _model_schema(model: type[BaseModel], components: dict[str, Any], mode: str) -> dict[str, Any]:
    schema = model.model_json_schema(ref_template=REF_TEMPLATE, mode=mode)  # type: ignore[arg-type]
    for name, sub in schema.pop("$defs", {}).items():
        components[name] = sub
    return schema


def create_app(
    settings: ServerSettings | None = None,
    *,
    ctx: ToolContext | None = None,
    store: SceneStoreAPI | None = None,
) -> FastAPI:
    """The HTTP/JSON + MCP app. Without ``ctx`` it opens ``settings.db_url`` and runs a wall-clock
    ``ToolContext`` with the simulated robot, stepped every ``settings.tick_s``."""
    settings = settings or ServerSettings()
    check_exposure(settings.host, settings.tokens)  # settings built with model_copy skip the validator
    owns_store = ctx is None and store is None
    if ctx is None:
        scene_store = store or open_store(settings.db_url)
        ctx = ToolContext(scene_store, settings.tools, clock=WallClock(), state=agent_state_for(scene_store))
    tool_ctx: ToolContext = ctx
    from router import ConfirmationGate

    gate = ConfirmationGate(tool_ctx)
    sessions = SessionGuard(
        tool_ctx, max_per_principal=settings.max_sessions_per_principal, idle_s=settings.session_idle_s
    )
    tool_ctx.events.limit_bytes(settings.event_replay_bytes)
    streams = EventStreams(tool_ctx, sessions, settings)
    retention = Retention(tool_ctx, sessions, settings)

    def mcp_admit(context: Any, session_id: str, kind: ToolKind) -> bool:
        principal = http_principal(settings, context)
        return sessions.admit_tool(principal, check_session_id(session_id), kind)

    mcp = RegistryMCPServer(tool_ctx, http_role_resolver(settings), admit=mcp_admit, gate=gate)
    security = transport_security(settings)
    mcp_app = mcp.streamable_http_app(
        streamable_http_path="/mcp",
        max_request_body_size=settings.max_body_bytes,
        transport_security=security,
        host=settings.host,
    )

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        async def ticker() -> None:
            while True:
                await anyio.to_thread.run_sync(tool_ctx.advance)
                await anyio.to_thread.run_sync(retention.maybe_prune)
                await asyncio.sleep(settings.tick_s)

        task = asyncio.create_task(ticker())
        if settings.preload_models:
            cfg = getattr(_app.state, "router_config", None) or RouterConfig.from_env()
            _app.state.models = ModelWarmup(cfg.asr, settings.tools)
            _app.state.models.start()
        feed = asyncio.create_task(mcp.hub.run(settings.version_feed_s))  # MCP resource notifications
        try:
            async with mcp.session_manager.run():
                yield
        finally:
            for t in (task, feed):
                t.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await t
            tool_pool.shutdown(wait=False, cancel_futures=True)
            if owns_store:
                tool_ctx.close_state()
                tool_ctx.store.close()

    dev_note = (
        " Local-dev tokens (loopback only): dev-viewer, dev-agent, dev-operator."
        if any(t in settings.tokens for t in ("dev-viewer", "dev-agent", "dev-operator"))
        else ""
    )
    app = FastAPI(
        title=API_TITLE,
        version="0.1.0",
        description=(
            "Typed tools over the live Scene Model. Send `Authorization: Bearer <token>`; roles: viewer "
            "(read), agent (read, session, propose), operator (everything, and accepting proposals)."
            f"{dev_note} MCP (streamable HTTP) at /mcp."
        ),
        lifespan=lifespan,
    )
    # A small pool: more threads than cores only add GIL hand-offs for these CPU-bound calls.
    tool_pool = concurrent.futures.ThreadPoolExecutor(
        max_workers=settings.tool_threads, thread_name_prefix="tool"
    )
    app.state.ctx = tool_ctx
    app.state.gate = gate
    app.state.settings = settings
    app.state.mcp = mcp
    app.state.sessions = sessions
    app.state.streams = streams
    app.state.retention = retention

    def _forget_dialogue(session_id: str) -> None:  # a dropped session takes the PTT agent's history along
        agent = getattr(app.state, "ptt_agent", None)
        if agent is not None:
            agent.forget_session(session_id)

    sessions.on_drop.append(_forget_dialogue)
    from router import RouterConfig

    from ._models import ModelWarmup

    # ASR + embeddings load in the background at start (``/healthz`` says when they are ready)
    app.state.models = ModelWarmup(RouterConfig.from_env().asr, settings.tools, preload=False)
    from .ptt import router as ptt_router  # POST /v1/ptt (router engineer)

    app.include_router(ptt_router)
    from .client_static import mount_client
    from .map_routes import router as map_router  # GET /v1/scene/mesh, /v1/scene/gaussians
    from .streaming import router as stream_router  # WebSocket /v1/stream, GET /v1/scene/splats.spz
    from .whoami import router as me_router  # GET /v1/me

    app.include_router(map_router)
    app.include_router(stream_router)
    app.include_router(me_router)
    mount_client(app)  # the operator's web client at /client/

    # -- errors -----------------------------------------------------------------------------
    from router import RouterError, RouterRuntimeError

    def error_response(exc: Exception, scope: Scope | None = None) -> JSONResponse | None:
        """The typed answer of one of our exceptions, by type (None: not ours, a plain 500)."""
        if isinstance(exc, RouterRuntimeError):  # a developer fault: 500, and the trace in the log
            log.error("router fault: %s", exc, exc_info=exc)
            return _payload_response(exc.http_status, exc.to_payload())
        if isinstance(exc, ServerError):
            headers = www_authenticate(scope) if exc.http_status == 401 else None
            return _payload_response(exc.http_status, exc.to_payload(), headers)
        if isinstance(exc, ToolError | ToolRuntimeError | RouterError):
            return _payload_response(exc.http_status, exc.to_payload())
        return None

    async def _typed_error(_r: Request, exc: Exception) -> JSONResponse:
        resp = error_response(exc, _r.scope)
        assert resp is not None
        return resp

    for exc_type in (ToolError, ToolRuntimeError, ServerError, RouterError):
        app.add_exception_handler(exc_type, _typed_error)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_r: Request, exc: StarletteHTTPException) -> JSONResponse:
        codes = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 413: "payload_too_large"}
        detail = exc.detail if isinstance(exc.detail, str) else json.dumps(exc.detail)
        return _payload_response(
            exc.status_code,
            {
                "error": codes.get(exc.status_code, "http_error"),
                "message": detail,
                "field": None,
                "issues": [],
            },
            dict(exc.headers) if exc.headers else None,
        )

    @app.exception_handler(RequestValidationError)
    async def _validation(_r: Request, exc: RequestValidationError) -> JSONResponse:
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
        return _payload_response(
            422, {"error": "invalid_request", "message": msg, "field": first, "issues": issues}
        )

    # -- auth -------------------------------------------------------------------------------
    async def principal_dep(authorization: Annotated[str | None, Header()] = None) -> Principal:
        return principal_from_header(authorization, settings.tokens)

    async def role_dep(principal: Annotated[Principal, Depends(principal_dep)]) -> Role:
        return principal.role

    RoleDep = Annotated[Role, Depends(role_dep)]
    PrincipalDep = Annotated[Principal, Depends(principal_dep)]

    # -- discovery (RFC 9728) -----------------------------------------------------------------
    @app.get("/.well-known/oauth-protected-resource", tags=["meta"])
    @app.get("/.well-known/oauth-protected-resource/mcp", tags=["meta"], include_in_schema=False)
    def oauth_protected_resource(request: Request) -> JSONResponse:
        """OAuth 2.0 Protected Resource Metadata (RFC 9728) for /mcp (static bearer tokens: no issuer)."""
        return JSONResponse(
            protected_resource_metadata(request.scope), headers={"Cache-Control": "max-age=3600"}
        )

    # -- health and tools -------------------------------------------------------------------
    @app.get("/healthz", tags=["meta"])
    def healthz() -> dict[str, Any]:
        """Liveness: the store answers, the robot gateway state, and whether the request path's models
        (embedded ASR, text embeddings) have finished loading."""
        try:
            version = tool_ctx.store.latest_version(settings.tools.scene_id)
            ok = True
        except Exception:  # a health probe reports, never raises
            version, ok = None, False
        models = app.state.models
        return {
            "ok": ok,
            "scene_version": version,
            "robot_connected": tool_ctx.robot.state().connected,
            "models_ready": models.ready(),
            "models": {k: v.model_dump() for k, v in models.status().items()},
        }

    @app.get("/v1/tools", tags=["tools"])
    def list_tools(role: RoleDep) -> list[dict[str, Any]]:
        """Every tool: name, kind, description, annotations, input and output JSON Schemas."""
        return [spec.describe() for spec in get_registry().values()]

    async def run_tool(name: str, body: bytes, principal: Principal, session_id: str) -> bytes:
        """One tool call from its raw body: role check, body limit, JSON, session, then the call."""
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
            create = sessions.admit_tool(principal, session_id, spec.kind)
        if _runs_inline(name, settings):
            result = execute(tool_ctx, name, arguments, session_id, create_session=create)
        else:
            loop = asyncio.get_running_loop()
            result = await loop.run_in_executor(
                tool_pool,
                functools.partial(execute, tool_ctx, name, arguments, session_id, create_session=create),
            )
        return result.model_dump_json().encode()

    async def call_tool(name: str, request: Request, principal: Principal, session_id: str) -> Response:
        content = await run_tool(name, await request.body(), principal, session_id)
        return Response(content=content, media_type="application/json")

    components: dict[str, Any] = {}
    tool_ops: dict[str, tuple[dict[str, Any], dict[str, Any], str]] = {}
    for name, spec in get_registry().items():
        tool_ops[name] = (
            _model_schema(spec.args_model, components, "validation"),
            _model_schema(spec.result_model, components, "serialization"),
            spec.description,
        )

    def request_principal_session(request: Request) -> tuple[Principal, str]:
        """Principal and session from the headers (plain parsing: the tool routes are the hot path)."""
        principal = principal_from_header(request.headers.get("authorization"), settings.tokens)
        return principal, check_session_id(request.headers.get("x-session-id") or "default")

    def make_route(tool_name: str) -> Callable[..., Awaitable[Response]]:
        async def route(request: Request) -> Response:
            principal, session = request_principal_session(request)
            return await call_tool(tool_name, request, principal, session)

        route.__name__ = f"tool_{tool_name}"
        return route

    error_schema = {"$ref": "#/components/schemas/ErrorBody"}
    for name, (in_s, out_s, desc) in tool_ops.items():
        app.post(
            f"/v1/tools/{name}",
            tags=["tools"],
            summary=name,
            description=desc,
            openapi_extra={
                "parameters": [
                    {
                        "name": "X-Session-Id",
                        "in": "header",
                        "required": False,
                        "schema": {"type": "string", "minLength": 1, "maxLength": 200, "default": "default"},
                        "description": "the operator session (highlights, proposals, history are per session)",
                    }
                ],
                "requestBody": {"required": False, "content": {"application/json": {"schema": in_s}}},
                "responses": {
                    "200": {
                        "description": "the tool's result",
                        "content": {"application/json": {"schema": out_s}},
                    },
                    "4XX": {
                        "description": "typed error",
                        "content": {"application/json": {"schema": error_schema}},
                    },
                },
            },
        )(make_route(name))

    @app.post("/v1/tools/{name}", tags=["tools"], include_in_schema=False)
    async def unknown_tool(name: str, request: Request) -> Response:
        principal, session = request_principal_session(request)
        return await call_tool(name, request, principal, session)

    # -- scene ------------------------------------------------------------------------------
    @app.get("/v1/scene", tags=["scene"])
    def get_scene(
        role: RoleDep, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None
    ) -> Response:
        """The latest Scene Model (with the robot's current pose), or the one at ``version``."""
        scene = tool_ctx.scene_with_robot() if version is None else tool_ctx.view(version).scene
        return Response(content=scene.model_dump_json(), media_type="application/json")

    @app.get("/v1/scene/objects/{object_id}", tags=["scene"])
    def get_object(
        role: RoleDep,
        object_id: Annotated[int, Path(ge=0, le=2**31 - 1)],
        version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
    ) -> dict[str, Any]:
        """One object, resolved through the merge lineage (an absorbed id returns its survivor)."""
        view = tool_ctx.view(version)
        obj, ref = tool_ctx.resolve(view, object_id)
        return {"ref": ref.model_dump(mode="json"), "object": obj.model_dump(mode="json")}

    # -- sessions ---------------------------------------------------------------------------
    SessionPath = Annotated[str, Path(min_length=1, max_length=200)]

    @app.get("/v1/sessions/{session_id}", tags=["sessions"])
    def get_session(principal: PrincipalDep, session_id: SessionPath) -> dict[str, Any]:
        """Your session's state: highlights, view target, operator pose, recent dialogue (another
        token's session is a 403; a session nobody opened is a 404)."""
        if not sessions.check_read(principal, session_id) or not tool_ctx.has_session(session_id):
            raise NotFoundError(f"no session {session_id!r}", field="session_id")
        s = tool_ctx.session(session_id)
        with s.lock:
            return {
                "session_id": session_id,
                "highlights": list(s.highlights),
                "look_at": s.look_at,
                "look_at_object": s.look_at_object,
                "operator_pose": s.operator_pose.model_dump() if s.operator_pose else None,
                "history": [t.model_dump(mode="json") for t in list(s.history)[-50:]],
            }

    @app.put("/v1/sessions/{session_id}/operator_pose", tags=["sessions"])
    def put_operator_pose(
        principal: PrincipalDep, session_id: SessionPath, pose: OperatorPose
    ) -> dict[str, Any]:
        """The headset reports the operator's floor pose (used for 'left of ... from the operator')."""
        require_role(principal.role, Role.AGENT, Role.OPERATOR, action="report the operator pose")
        sessions.claim(principal, session_id)
        p2 = pose.to_pose()
        tool_ctx.set_operator_pose(session_id, p2)
        return {"session_id": session_id, "operator_pose": p2.model_dump()}

    # -- proposals --------------------------------------------------------------------------
    def visible_proposal(principal: Principal, p: Proposal) -> bool:
        return principal.role is Role.OPERATOR or sessions.owner(p.session_id) == principal.id

    @app.get("/v1/proposals", tags=["proposals"])
    def list_proposals(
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
        if session_id is not None:
            sessions.check_read(principal, session_id, operator_may=True)
        items = [
            p
            for p in tool_ctx.proposals.list(session_id=session_id, status=status)
            if visible_proposal(principal, p)
        ]
        items.sort(key=lambda p: p.created_at, reverse=True)
        n = min(limit or settings.page_limit, settings.page_limit)
        page = items[offset : offset + n]
        return JSONResponse(
            content=[p.model_dump(mode="json") for p in page], headers={"X-Total-Count": str(len(items))}
        )

    @app.get("/v1/proposals/{proposal_id}", tags=["proposals"])
    def get_proposal(
        principal: PrincipalDep, proposal_id: Annotated[str, Path(max_length=64)]
    ) -> dict[str, Any]:
        p = tool_ctx.proposals.get(proposal_id)
        if not visible_proposal(principal, p):
            raise NotFoundError(f"no proposal {proposal_id!r}", field="proposal_id")
        return p.model_dump(mode="json")

    def _outcome(outcome: BaseModel) -> JSONResponse:
        data = outcome.model_dump(mode="json")
        status = 200 if data["status"] in ("executed", "duplicate", "declined") else 409
        return JSONResponse(status_code=status, content=data)

    @app.post("/v1/proposals/{proposal_id}/accept", tags=["proposals"])
    def accept_proposal(role: RoleDep, proposal_id: Annotated[str, Path(max_length=64)]) -> JSONResponse:
        """Operator only: re-validate on the newest Scene Model and release the goal to the robot once."""
        require_role(role, Role.OPERATOR, action="accept a proposal")
        return _outcome(gate.accept(proposal_id, role=role.value))

    @app.post("/v1/proposals/{proposal_id}/decline", tags=["proposals"])
    def decline_proposal(role: RoleDep, proposal_id: Annotated[str, Path(max_length=64)]) -> JSONResponse:
        """Operator only: drop the proposal; nothing is sent."""
        require_role(role, Role.OPERATOR, action="decline a proposal")
        return _outcome(gate.decline(proposal_id, role=role.value))

    # -- events -----------------------------------------------------------------------------
    @app.get("/v1/events", tags=["events"])
    async def events(
        principal: PrincipalDep,
        session_id: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
        since: Annotated[int, Query(ge=0, le=2**53)] = 0,
        limit: Annotated[int | None, Query(ge=1, le=100_000)] = None,
        last_event_id: Annotated[str | None, Header(max_length=20)] = None,
    ) -> StreamingResponse:
        """Server-sent events: scene_version, highlights, viewpoint, memory, proposal, mission.

        ``since`` (or a reconnecting client's ``Last-Event-ID`` header) replays buffered events after
        that sequence number; ``limit`` closes the stream after that many events (for scripts and
        tests). You see global events and your own sessions' (operators: every session's). A client
        that falls ``sse_queue_events`` behind gets a final ``event: overflow`` (``{"last_seq"}``:
        reconnect with ``?since=``) and is dropped; each token holds at most
        ``max_sse_per_principal`` streams (429)."""
        if last_event_id is not None and last_event_id.strip():
            if not last_event_id.strip().isdigit():
                raise BadRequestError("Last-Event-ID must be an event sequence number", field="Last-Event-ID")
            since = max(since, min(int(last_event_id), 2**53))
        if session_id is not None:
            sessions.check_read(principal, session_id, operator_may=True)
        return streams.open(principal, session_id, since, limit)

    # -- OpenAPI with the tools' generated schemas ----------------------------------------------
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=API_TITLE, version="0.1.0", description=app.description, routes=app.routes
            )
            comps = schema.setdefault("components", {})
            comps.setdefault("schemas", {}).update(components)
            comps["schemas"]["ErrorBody"] = {
                "type": "object",
                "properties": {
                    "error": {"type": "string"},
                    "message": {"type": "string"},
                    "field": {"type": ["string", "null"]},
                    "issues": {"type": "array", "items": {"type": "object"}},
                },
                "required": ["error", "message"],
            }
            comps["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            schema["security"] = [{"bearer": []}]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    mcp_guard = MCPGuard(
        mcp_app,
        settings,
        routes=lambda: [r for r in app.router.routes if getattr(r, "path", None) != ""],
        live=lambda: set(getattr(mcp.session_manager, "_server_instances", {})),
    )
    app.state.mcp_guard = mcp_guard
    app.mount("/", mcp_guard)
    app.add_middleware(_ToolFastPath, call=run_tool, settings=settings, error_payload=error_response)
    # outermost first: Host / Origin, then the streamed body limit (refuses before reading)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes, upload_limit=settings.max_audio_bytes)
    app.add_middleware(HostOriginGuard, policy=HostPolicy(security))
    return app
