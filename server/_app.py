"""The FastAPI app: tools over HTTP/JSON, the Scene Model, proposals, server-sent events, and MCP at /mcp.

``create_app`` builds the long-lived state once and puts it on ``app.state`` (``ctx``, ``gate``,
``settings``, ``router_config``, ``sessions``, ``streams``, ``retention``, ``mcp``, ``tool_pool``,
``models``); every area is one ``APIRouter`` module that reads that state from the request
(``server/_routes_*.py``, ``ptt``, ``map_routes``, ``streaming``, ``whoami``). A new area is one more
``app.include_router(...)`` line in ``_ROUTERS``'s order below.
"""

import asyncio
import concurrent.futures
import contextlib
from collections.abc import AsyncIterator, Iterable
from typing import Any

import anyio.to_thread
from fastapi import APIRouter, FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.routing import BaseRoute

from router import ConfirmationGate, RouterConfig
from scene_model import SceneStoreAPI, open_store
from tools import ToolContext, ToolKind, server_context

from . import (
    _routes_events,
    _routes_meta,
    _routes_proposals,
    _routes_scene,
    _routes_sessions,
    _routes_tools,
    map_routes,
    ptt,
    scenes_route,
    streaming,
    whoami,
)
from ._hostcheck import HostOriginGuard, HostPolicy, transport_security
from ._http_errors import ERROR_BODY_SCHEMA, error_response, install_error_handlers
from ._limits import BodyLimit
from ._mcp import RegistryMCPServer, http_principal, http_role_resolver
from ._mcpguard import MCPGuard
from ._models import ModelWarmup
from ._retention import Retention
from ._robot_feed import RobotPoseFeed
from ._sessions import SessionGuard, check_session_id
from ._settings import ServerSettings, check_exposure
from ._streams import EventStreams
from .client_static import mount_client

API_TITLE = "CognitiveReality tool server"

# one router per area; order matters only for the tool routes (each tool before /v1/tools/{name})
_ROUTERS: tuple[APIRouter, ...] = (
    _routes_meta.router,  # /healthz, /.well-known/oauth-protected-resource
    _routes_tools.router,  # GET /v1/tools, POST /v1/tools/<name>
    _routes_scene.router,  # GET /v1/scene, /v1/scene/objects/{id}
    _routes_sessions.router,  # /v1/sessions/{id}
    _routes_proposals.router,  # /v1/proposals
    _routes_events.router,  # GET /v1/events (SSE)
    ptt.router,  # POST /v1/ptt
    map_routes.router,  # GET /v1/scene/mesh, /v1/scene/gaussians
    scenes_route.router,  # GET /v1/scenes
    streaming.router,  # WebSocket /v1/stream, GET /v1/scene/splats.spz
    whoami.router,  # GET /v1/me
)


def _flat_routes(routes: Iterable[BaseRoute]) -> list[BaseRoute]:
    """The app's routes with included routers opened up (FastAPI keeps an ``include_router``-ed router
    as one entry whose ``original_router`` holds the routes; none here has a prefix)."""
    out: list[BaseRoute] = []
    for r in routes:
        inner = getattr(r, "original_router", None)
        out.extend(_flat_routes(inner.routes) if inner is not None else [r])
    return out


def _lifespan(settings: ServerSettings, mcp: RegistryMCPServer, owns_ctx: bool, owns_store: bool) -> Any:
    """The app's start and shutdown. At shutdown it stops what it started, and closes the tool context
    it built (``owns_ctx``: its dispatcher lease, event feed thread and agent state store, also over a
    store the caller handed in) and the store it opened (``owns_store``); a caller's ``ctx`` or store
    stays open."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        state = app.state
        ctx: ToolContext = state.ctx

        async def ticker() -> None:
            while True:
                await anyio.to_thread.run_sync(ctx.advance)
                await anyio.to_thread.run_sync(state.robot_feed.tick)
                await anyio.to_thread.run_sync(state.retention.maybe_prune)
                await asyncio.sleep(settings.tick_s)

        task = asyncio.create_task(ticker())
        if settings.preload_models:
            state.models = ModelWarmup(state.router_config.asr, settings.tools)
            state.models.start()
        feed = asyncio.create_task(mcp.hub.run(settings.version_feed_s))  # MCP resource notifications
        try:
            async with mcp.session_manager.run():
                yield
        finally:
            for t in (task, feed):
                t.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await t
            await streaming.close_stereo_sessions(app)
            state.tool_pool.shutdown(wait=False, cancel_futures=True)
            if owns_ctx:
                ctx.close_state()
            if owns_store:
                ctx.store.close()

    return lifespan


def _openapi(app: FastAPI) -> None:
    """The OpenAPI document with the tools' generated schemas and the typed error body."""
    components = _routes_tools.tool_components()

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=API_TITLE, version="0.1.0", description=app.description, routes=app.routes
            )
            comps = schema.setdefault("components", {})
            comps.setdefault("schemas", {}).update(components)
            comps["schemas"]["ErrorBody"] = ERROR_BODY_SCHEMA
            comps["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            schema["security"] = [{"bearer": []}]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def create_app(
    settings: ServerSettings | None = None,
    *,
    ctx: ToolContext | None = None,
    store: SceneStoreAPI | None = None,
    router_config: RouterConfig | None = None,
) -> FastAPI:
    """The HTTP/JSON + MCP app. Without ``ctx`` it opens ``settings.db_url`` and runs a wall-clock
    ``ToolContext`` with the simulated robot, stepped every ``settings.tick_s``. ``router_config``
    (default: ``RouterConfig.from_env()``, read once here) configures push-to-talk."""
    settings = settings or ServerSettings()
    check_exposure(settings.host, settings.tokens)  # settings built with model_copy skip the validator
    owns_ctx = ctx is None
    owns_store = owns_ctx and store is None
    if ctx is None:
        scene_store = store or open_store(settings.db_url)
        ctx = server_context(scene_store, settings.tools, replay_bytes=settings.event_replay_bytes)
    tool_ctx: ToolContext = ctx
    router_config = router_config if router_config is not None else RouterConfig.from_env()
    gate = ConfirmationGate(tool_ctx)
    sessions = SessionGuard(
        tool_ctx, max_per_principal=settings.max_sessions_per_principal, idle_s=settings.session_idle_s
    )
    tool_ctx.events.limit_bytes(settings.event_replay_bytes)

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
        lifespan=_lifespan(settings, mcp, owns_ctx, owns_store),
    )
    state = app.state
    state.ctx = tool_ctx
    state.gate = gate
    state.settings = settings
    state.router_config = router_config
    state.mcp = mcp
    state.sessions = sessions
    state.robot_feed = RobotPoseFeed(tool_ctx, settings.robot_event_hz)
    state.streams = EventStreams(tool_ctx, sessions, settings, state.robot_feed)
    state.retention = Retention(tool_ctx, sessions, settings)
    # A small pool: more threads than cores only add GIL hand-offs for these CPU-bound calls.
    state.tool_pool = concurrent.futures.ThreadPoolExecutor(
        max_workers=settings.tool_threads, thread_name_prefix="tool"
    )
    # ASR + embeddings load in the background at start (``/healthz`` says when they are ready)
    state.models = ModelWarmup(router_config.asr, settings.tools, preload=False)

    def _forget_dialogue(session_id: str) -> None:  # a dropped session takes the PTT agent's history along
        agent = getattr(state, "ptt_agent", None)
        if agent is not None:
            agent.forget_session(session_id)

    sessions.on_drop.append(_forget_dialogue)

    for area in _ROUTERS:
        app.include_router(area)
    mount_client(app)  # the operator's web client at /client/
    install_error_handlers(app)
    _openapi(app)

    mcp_guard = MCPGuard(
        mcp_app,
        settings,
        routes=lambda: [r for r in _flat_routes(app.router.routes) if getattr(r, "path", None) != ""],
        live=lambda: set(getattr(mcp.session_manager, "_server_instances", {})),
    )
    state.mcp_guard = mcp_guard
    app.mount("/", mcp_guard)
    app.add_middleware(_routes_tools.ToolFastPath, state=state, error_payload=error_response)
    # outermost first: Host / Origin, then the streamed body limit (refuses before reading)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes, upload_limit=settings.max_audio_bytes)
    app.add_middleware(HostOriginGuard, policy=HostPolicy(security))
    return app
