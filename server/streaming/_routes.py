"""``/v1/stream`` (WebSocket): the live Gaussians and mesh as a snapshot, then deltas; and
``GET /v1/scene/splats.spz``: the newest snapshot's ``.spz`` file.

Any role may read the map (as ``/v1/scene/mesh`` and ``/v1/scene/gaussians``), so any valid token may
stream it. The Host / Origin guard in front of the app refuses a bad Origin before the handshake; the token
comes in an ``Authorization`` header (programs) or as the first message (browsers cannot set headers on a
WebSocket, and a token never goes in a URL): ``{"type": "auth", "token": "..."}`` within
``auth_timeout_s``. Refusals close the socket with ``4000 + HTTP status`` (4401 unauthenticated, 4429 too
many streams, 4400 a malformed message) and the reason; a message above ``max_message_bytes`` closes it
with 1009.

Client messages (JSON text): ``{"type": "resync"}`` (a sequence gap: send the newest snapshot) and
``{"type": "stats"}`` (answered with the connection's counters) and ``{"type": "pose", "position": [x, y,
z]}`` (the operator's head in the map frame, metres: the server chooses a capped client's resident set by
it, see ``_resident``). Server frames: binary, see ``_hub.FRAME``;
one text ``hello`` after authentication, the ``stats`` answers, and a ``tick`` (``{"seq", "version"}``)
after ``tick_s`` without frames, so a client notices that the last frame it should have had was lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, FastAPI, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from scene_model import SplatsHeader

from .._auth import Principal, principal_from_header, role_from_header
from .._bounds import Coord
from .._errors import (
    AuthenticationError,
    BadRequestError,
    NotFoundError,
    PayloadTooLargeError,
    ServerError,
    TooManyError,
)
from ._hub import FRAME, SplatHub, StreamClient, StreamSettings

router = APIRouter(tags=["stream"])


class AuthMessage(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["auth"]
    token: str = Field(min_length=1, max_length=1024)


class ResyncMessage(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["resync"]


class StatsMessage(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["stats"]


class PoseMessage(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["pose"]
    position: list[Coord] = Field(
        min_length=3, max_length=3, description="the operator's head, map frame, metres"
    )


ClientMessage = TypeAdapter(
    Annotated[ResyncMessage | StatsMessage | PoseMessage, Field(discriminator="type")]
)


def hub_of(app: FastAPI) -> SplatHub:
    """The app's hub, made on first use (``app.state.stream_settings`` may set its limits)."""
    hub: SplatHub | None = getattr(app.state, "splat_hub", None)
    if hub is None:
        settings = getattr(app.state, "stream_settings", None) or StreamSettings()
        hub = SplatHub(app.state.ctx.store, app.state.settings.tools.scene_id, settings)
        app.state.splat_hub = hub
    return hub


async def _text(ws: WebSocket, limit: int, timeout: float | None = None) -> str | None:
    """The next text message (None: the client left); ``BadRequestError`` for binary or oversized ones."""
    msg = await asyncio.wait_for(ws.receive(), timeout)
    if msg["type"] == "websocket.disconnect":
        return None
    text = msg.get("text")
    if text is None:
        raise BadRequestError("client messages are JSON text", field="message")
    if len(text) > limit:
        raise PayloadTooLargeError(f"message of {len(text)} characters exceeds {limit}", field="message")
    return str(text)


async def _authenticate(ws: WebSocket, hub: SplatHub) -> Principal | None:
    tokens = ws.app.state.settings.tokens
    header = ws.headers.get("authorization")
    if header:
        return principal_from_header(header, tokens)
    try:
        text = await _text(ws, hub.settings.max_message_bytes, hub.settings.auth_timeout_s)
    except TimeoutError as exc:
        raise AuthenticationError(
            f"no auth message within {hub.settings.auth_timeout_s:g} s: send "
            '{"type": "auth", "token": "..."} first'
        ) from exc
    if text is None:
        return None
    try:
        msg = AuthMessage.model_validate_json(text)
    except ValidationError as exc:
        raise AuthenticationError(
            'the first message must be {"type": "auth", "token": "..."}: '
            + "; ".join(f"{'.'.join(map(str, e['loc'])) or 'message'}: {e['msg']}" for e in exc.errors())[:80]
        ) from exc
    return principal_from_header(f"Bearer {msg.token}", tokens)


async def _close(ws: WebSocket, exc: ServerError) -> None:
    code = 1009 if isinstance(exc, PayloadTooLargeError) else 4000 + exc.http_status
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await ws.close(code=code, reason=exc.reason.encode()[:120].decode(errors="ignore"))


async def _sender(ws: WebSocket, hub: SplatHub, c: StreamClient) -> None:
    while True:
        try:
            kind, art = await asyncio.wait_for(c.queue.get(), hub.settings.tick_s)
        except TimeoutError:  # idle: say where the sequence is, so a client sees a lost last frame
            await ws.send_text(json.dumps({"type": "tick", "seq": c.seq, "version": c.version}))
            continue
        frame = await hub.frame_for(c, kind, art)
        if frame is not None:
            await ws.send_bytes(frame)  # waits while the socket's buffer is full: the queue fills instead


@router.websocket("/v1/stream")
async def stream(ws: WebSocket) -> None:
    """The scene stream (see the module's docstring and docs/streaming.md)."""
    hub = hub_of(ws.app)
    await ws.accept()
    try:
        principal = await _authenticate(ws, hub)
        if principal is None:
            return
        if len(hub.clients) >= hub.settings.max_clients:
            raise TooManyError(f"the server streams to at most {hub.settings.max_clients} clients")
        if hub.count(principal.id) >= hub.settings.max_per_principal:
            raise TooManyError(f"one token may hold at most {hub.settings.max_per_principal} streams")
    except ServerError as exc:
        await _close(ws, exc)
        return
    client = hub.join(principal.id)
    sender = asyncio.create_task(_sender(ws, hub, client))
    try:
        hello = {"type": "hello", "role": principal.role.value, "frame_header_bytes": FRAME.size}
        await ws.send_text(json.dumps(hello))
        while True:
            text = await _text(ws, hub.settings.max_message_bytes)
            if text is None:
                break
            try:
                msg = ClientMessage.validate_json(text)
            except ValidationError as exc:
                e = exc.errors()[0]
                where = ".".join(map(str, e["loc"][1:])) or "type"
                raise BadRequestError(
                    f"bad message: {where}: {e['msg']} (send resync, stats or pose)", field=where
                ) from exc
            if isinstance(msg, ResyncMessage):
                hub.resync(client)
            elif isinstance(msg, PoseMessage):
                hub.move(client, np.array(msg.position, np.float64))
            else:
                s = client.stats
                await ws.send_text(json.dumps({"type": "stats", "version": client.version, "seq": client.seq,
                                               **s.__dict__}))  # fmt: skip
    except ServerError as exc:
        await _close(ws, exc)
    except WebSocketDisconnect:
        pass
    finally:
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            await sender
        hub.leave(client)


VersionQ = Annotated[int | None, Query(ge=1, le=2**31 - 1)]


@router.get("/v1/scene/splats.spz", responses={200: {"content": {"application/x-spz": {}}}})
def get_spz(request: Request, version: VersionQ = None) -> Response:
    """The Gaussians of the newest version (at or before ``?version=``) as a ``.spz`` file (SPZ v2)."""
    state = request.app.state
    role_from_header(request.headers.get("authorization"), state.settings.tokens)
    art = state.ctx.store.get_artifact("splats", version, state.settings.tools.scene_id)
    if art is None:
        raise NotFoundError("no Gaussians have been published yet", field="version" if version else None)
    headers = {
        "ETag": f'"{art.sha256}"',
        "X-Scene-Version": str(art.version),
        "Cache-Control": "no-cache",
        "Access-Control-Expose-Headers": "ETag, X-Scene-Version",
    }
    if headers["ETag"] in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers=headers)
    return Response(content=SplatsHeader.spz_of(art.data), media_type="application/x-spz", headers=headers)
