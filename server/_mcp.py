"""The MCP server (official SDK 2.x, ``MCPServer``): the tool registry (same names, input and output
schemas and annotations as HTTP), the Scene Model as resources with live subscriptions, prompts,
completion, logging, progress, and robot motion confirmed through elicitation (see docs/tools.md, MCP).

Protocol revisions: the handshake era (2024-11-05, 2025-03-26, 2025-06-18, 2025-11-25) in full;
2026-07-28 (stateless envelope) for tools, resources, ``subscriptions/listen``, prompts and completion,
where robot tools return the pending proposal (no server-to-client requests on that wire)."""

from __future__ import annotations

import asyncio
import functools
import json
import logging
from collections.abc import Callable
from functools import partial
from typing import Any

import anyio.to_thread
import mcp_types as mt
from mcp.server import NotificationOptions
from mcp.server.context import CallNext, HandlerResult, ServerRequestContext
from mcp.server.mcpserver import MCPServer
from mcp.server.mcpserver.context import Context
from mcp.shared.exceptions import MCPError

from tools import (
    ProposalResult,
    ToolContext,
    ToolError,
    ToolKind,
    ToolRuntimeError,
    execute,
    get_registry,
    validate_arguments,
)

from ._auth import Principal, principal_from_header, require_tool, role_from_header
from ._errors import BadRequestError, ServerError
from ._mcp_confirm import ElicitedConfirmation, wants_elicitation
from ._mcp_live import LEVELS, LiveHub, connection_of, current_peer
from ._mcp_prompts import PROMPTS, complete, get_prompt
from ._mcp_resources import TEMPLATES, SceneResources
from ._settings import Role, ServerSettings

VERSION = "0.2.0"
INSTRUCTIONS = (
    "Tools and resources over a robot's live 3D map (the Scene Model). Read tools change nothing; session "
    "tools change highlights, the view and the memory; robot tools (navigate_to, start_mission) create a "
    "pending proposal that only a human operator can release: if you declare the elicitation capability "
    "the server asks your human (accept / decline) and the answer goes through the same confirmation gate "
    "(operator role required, re-checked against the newest map, sent once); otherwise the operator accepts "
    "in the operator UI. cancel_mission stops at once. Resources: cogreal://scenes/{scene_id}/latest "
    "(subscribe for every new map version), .../versions/{version}, .../objects/{object_id} (with its merge "
    "lineage), .../quality. Prompts: inspect_worst_objects, changes_since, find_and_approach."
)
log = logging.getLogger("cogreal.mcp")
HEARTBEAT_AFTER_S = 1.0


class RegistryMCPServer(MCPServer[Any]):
    """``MCPServer`` that serves ``tools.get_registry()`` and the Scene Model resources."""

    def __init__(
        self,
        ctx: ToolContext,
        role_of: Callable[[Context[Any, Any] | None], Role],
        *,
        admit: Callable[[Context[Any, Any] | None, str, ToolKind], bool] | None = None,
        gate: Any | None = None,
        **kw: Any,
    ) -> None:
        """``admit(context, session_id, kind)``: the server's session check (raises to refuse; returns
        whether the call may create the session's state). None (stdio): every session is the process's.
        ``gate``: the server's ``ConfirmationGate`` (elicited confirmations go through it)."""
        super().__init__(
            name="cogreal",
            title="CognitiveReality",
            description="Typed tools and live resources over a robot's 3D map",
            instructions=INSTRUCTIONS,
            version=VERSION,
            log_level="WARNING",
            **kw,
        )
        self.ctx = ctx
        self._role_of = role_of
        self._admit = admit
        if gate is None:
            from router import ConfirmationGate

            gate = ConfirmationGate(ctx)
        self.gate = gate
        self.resources = SceneResources(ctx)
        self.hub = LiveHub(ctx, self._subscriptions)
        self.confirmation = ElicitedConfirmation(ctx, gate)
        low = self._lowlevel_server
        low.add_request_handler("resources/list", mt.PaginatedRequestParams, self._list_resources)
        low.add_request_handler("resources/templates/list", mt.PaginatedRequestParams, self._list_templates)
        low.add_request_handler("resources/read", mt.ReadResourceRequestParams, self._read_resource)
        low.add_request_handler("resources/subscribe", mt.SubscribeRequestParams, self._subscribe)
        low.add_request_handler("resources/unsubscribe", mt.UnsubscribeRequestParams, self._unsubscribe)
        low.add_request_handler("prompts/list", mt.PaginatedRequestParams, self._list_prompts)
        low.add_request_handler("prompts/get", mt.GetPromptRequestParams, self._get_prompt)
        low.add_request_handler("completion/complete", mt.CompleteRequestParams, self._complete)
        low.add_request_handler("logging/setLevel", mt.SetLevelRequestParams, self._set_level)
        low.middleware.append(self._track_peer)
        # resources.listChanged: the hub sends notifications/resources/list_changed
        low.create_initialization_options = partial(  # type: ignore[method-assign]
            low.create_initialization_options, NotificationOptions(resources_changed=True)
        )

    # -- connections -----------------------------------------------------------------------------
    async def _track_peer(self, ctx: ServerRequestContext[Any, Any], call_next: CallNext) -> HandlerResult:
        _check_progress_token(ctx)
        try:
            peer = self.hub.peer(connection_of(ctx))
        except AttributeError:  # not a connection-backed request (in-process modern dispatch)
            return await call_next(ctx)
        token = current_peer.set(peer.key)
        try:
            return await call_next(ctx)
        finally:
            current_peer.reset(token)

    # -- tools -----------------------------------------------------------------------------------
    async def list_tools(self) -> list[mt.Tool]:
        out = []
        for name, spec in get_registry().items():
            ann = spec.annotations
            out.append(
                mt.Tool(
                    name=name,
                    title=name.replace("_", " "),
                    description=spec.description,
                    input_schema=spec.input_schema(),
                    output_schema=spec.output_schema(),
                    annotations=mt.ToolAnnotations(
                        title=name.replace("_", " "),
                        read_only_hint=ann.read_only,
                        destructive_hint=ann.robot,
                        idempotent_hint=ann.idempotent,
                        open_world_hint=ann.robot,
                    ),
                )
            )
        return out

    def _tool_input_schema(self, name: str) -> dict[str, Any] | None:
        spec = get_registry().get(name)
        return None if spec is None else spec.input_schema()

    async def call_tool(
        self, name: str, arguments: dict[str, Any], context: Context[Any, Any] | None = None
    ) -> mt.CallToolResult:
        rctx = context.request_context if context is not None else None
        report = _reporter(rctx)
        try:
            role = self._role_of(context)
            spec = get_registry().get(name)
            if spec is not None:
                require_tool(role, name, spec.kind)
            session = _header(context, "x-session-id") or "default"
            if len(session) > 200:
                raise BadRequestError("X-Session-Id is longer than 200 characters", field="X-Session-Id")
            create = True
            if spec is not None and self._admit is not None:
                if spec.kind is not ToolKind.READ:
                    validate_arguments(name, arguments)  # a bad call claims no session
                create = self._admit(context, session, spec.kind)
            log.debug("tools/call %s", name)
            run = functools.partial(execute, self.ctx, name, arguments, session, create_session=create)
            result = await _with_heartbeat(anyio.to_thread.run_sync(run), report)
        except (ToolError, ToolRuntimeError, ServerError) as exc:
            payload = exc.to_payload()
            log.info("tools/call %s refused: %s (%s)", name, payload.get("error"), payload.get("message"))
            return _error(payload)
        if (
            isinstance(result, ProposalResult)
            and rctx is not None
            and spec is not None
            and spec.annotations.needs_confirmation
            and wants_elicitation(rctx)
        ):
            return await self.confirmation.run(rctx, role, result, report if _has_token(rctx) else None)
        data = result.model_dump(mode="json")
        return mt.CallToolResult(
            content=[mt.TextContent(type="text", text=json.dumps(data))], structured_content=data
        )

    # -- resources -------------------------------------------------------------------------------
    async def _list_resources(
        self, rctx: ServerRequestContext[Any, Any], params: mt.PaginatedRequestParams
    ) -> mt.ListResourcesResult:
        return await asyncio.to_thread(self.resources.list, params.cursor)

    async def _list_templates(
        self, rctx: ServerRequestContext[Any, Any], params: mt.PaginatedRequestParams
    ) -> mt.ListResourceTemplatesResult:
        return mt.ListResourceTemplatesResult(resource_templates=list(TEMPLATES))

    async def _read_resource(
        self, rctx: ServerRequestContext[Any, Any], params: mt.ReadResourceRequestParams
    ) -> mt.ReadResourceResult:
        return await asyncio.to_thread(self.resources.read, str(params.uri))

    async def _subscribe(
        self, rctx: ServerRequestContext[Any, Any], params: mt.SubscribeRequestParams
    ) -> mt.EmptyResult:
        uri = str(params.uri)
        await asyncio.to_thread(self.resources.check, uri)
        self.hub.subscribe(self.hub.peer(connection_of(rctx)), uri)
        return mt.EmptyResult()

    async def _unsubscribe(
        self, rctx: ServerRequestContext[Any, Any], params: mt.UnsubscribeRequestParams
    ) -> mt.EmptyResult:
        uri = str(params.uri)
        peer = self.hub.peer(connection_of(rctx))
        if not self.hub.unsubscribe(peer, uri):
            from ._mcp_resources import parse_uri, resource_error

            parse_uri(uri)  # a malformed URI says so
            raise resource_error(
                mt.INVALID_PARAMS, "not_subscribed", "this session is not subscribed to that URI", uri, "uri"
            )
        return mt.EmptyResult()

    # -- prompts and completion --------------------------------------------------------------------
    async def _list_prompts(
        self, rctx: ServerRequestContext[Any, Any], params: mt.PaginatedRequestParams
    ) -> mt.ListPromptsResult:
        return mt.ListPromptsResult(prompts=[p.prompt for p in PROMPTS.values()])

    async def _get_prompt(
        self, rctx: ServerRequestContext[Any, Any], params: mt.GetPromptRequestParams
    ) -> mt.GetPromptResult:
        return await asyncio.to_thread(get_prompt, self.ctx, params.name, params.arguments)

    async def _complete(
        self, rctx: ServerRequestContext[Any, Any], params: mt.CompleteRequestParams
    ) -> mt.CompleteResult:
        return await asyncio.to_thread(complete, self.ctx, params)

    # -- logging ---------------------------------------------------------------------------------
    async def _set_level(
        self, rctx: ServerRequestContext[Any, Any], params: mt.SetLevelRequestParams
    ) -> mt.EmptyResult:
        if params.level not in LEVELS:
            raise MCPError(mt.INVALID_PARAMS, f"unknown log level {params.level!r}", {"field": "level"})
        self.hub.set_level(self.hub.peer(connection_of(rctx)), params.level)
        return mt.EmptyResult()


def _check_progress_token(ctx: ServerRequestContext[Any, Any]) -> None:
    """A progress token is a string or an integer (JSON ``true`` is neither, whatever pydantic thinks)."""
    params = ctx.params if isinstance(ctx.params, dict) else None
    meta = params.get("_meta") if params else None
    if isinstance(meta, dict) and "progressToken" in meta:
        token = meta["progressToken"]
        if isinstance(token, bool) or not isinstance(token, str | int):
            raise MCPError(
                mt.INVALID_PARAMS,
                "_meta.progressToken must be a string or an integer",
                {"error": "invalid_params", "field": "_meta.progressToken", "message": "wrong type"},
            )


def _has_token(rctx: ServerRequestContext[Any, Any] | None) -> bool:
    meta = rctx.meta if rctx is not None else None
    return bool(meta) and ("progressToken" in meta or "progress_token" in meta)  # type: ignore[operator]


def _reporter(rctx: ServerRequestContext[Any, Any] | None) -> Any:
    if rctx is None or not _has_token(rctx):
        return None
    session = rctx.session
    state = {"base": 0.0, "raw": -1.0, "sent": -1.0}

    async def report(progress: float, total: float | None, message: str | None) -> None:
        """Progress MUST increase: a phase that starts again from 0 (the mission after the heartbeats)
        continues from the last value sent; a value that would not increase is not sent."""
        if progress < state["raw"]:
            state["base"] = state["sent"]
        state["raw"] = progress
        value = state["base"] + progress
        if value <= state["sent"]:
            return
        state["sent"] = value
        await session.report_progress(value, None if total is None else state["base"] + total, message)

    return report


async def _with_heartbeat(work: Any, report: Any) -> Any:
    """Await ``work``; past ``HEARTBEAT_AFTER_S`` send a progress notification every 0.5 s (when asked)."""
    if report is None:
        return await work
    task = asyncio.ensure_future(work)
    done, _ = await asyncio.wait({task}, timeout=HEARTBEAT_AFTER_S)
    beats = 0
    while not done:
        beats += 1
        await report(float(beats), None, f"working ({HEARTBEAT_AFTER_S + 0.5 * (beats - 1):.1f} s)")
        done, _ = await asyncio.wait({task}, timeout=0.5)
    return task.result()


def _error(payload: dict[str, Any]) -> mt.CallToolResult:
    return mt.CallToolResult(content=[mt.TextContent(type="text", text=json.dumps(payload))], is_error=True)


def _header(context: Context[Any, Any] | None, name: str) -> str | None:
    if context is None:
        return None
    try:
        headers = context.headers
    except ValueError:
        return None
    if headers is None:
        return None
    for k, v in headers.items():
        if k.lower() == name:
            return v
    return None


def http_role_resolver(settings: ServerSettings) -> Callable[[Context[Any, Any] | None], Role]:
    """The role of an MCP request over HTTP: from its bearer token (the /mcp guard already checked it)."""

    def role_of(context: Context[Any, Any] | None) -> Role:
        return role_from_header(_header(context, "authorization"), settings.tokens)

    return role_of


def http_principal(settings: ServerSettings, context: Context[Any, Any] | None) -> Principal:
    """The principal of an MCP request over HTTP (from its bearer token)."""
    return principal_from_header(_header(context, "authorization"), settings.tokens)


def fixed_role(role: Role) -> Callable[[Context[Any, Any] | None], Role]:
    """stdio: the role is the one the process was started with."""
    return lambda _context: role
