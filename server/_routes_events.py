"""``GET /v1/events``: server-sent events (scene versions, highlights, proposals, missions)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import StreamingResponse

from ._deps import PrincipalDep
from ._errors import BadRequestError
from ._streams import EventStreams

router = APIRouter(tags=["events"])


@router.get("/v1/events")
async def events(
    request: Request,
    principal: PrincipalDep,
    session_id: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
    since: Annotated[int, Query(ge=0, le=2**53)] = 0,
    limit: Annotated[int | None, Query(ge=1, le=100_000)] = None,
    last_event_id: Annotated[str | None, Header(max_length=20)] = None,
    robot: Annotated[bool, Query(description="also the robot's pose ('robot' events)")] = False,
) -> StreamingResponse:
    """Server-sent events: scene_version, highlights, viewpoint, memory, proposal, mission,
    cancel_request (a stop taken by a worker that does not drive the robot, for its dispatcher); with
    ``robot=true`` also ``robot``: the robot's pose whenever it moved, at most ``robot_event_hz`` a
    second (``{"pose": {"x", "y", "yaw"}, "moving", "mission_id"}``; never replayed: the next sample
    supersedes it).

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
        request.app.state.sessions.check_read(principal, session_id, operator_may=True)
    streams: EventStreams = request.app.state.streams
    return streams.open(principal, session_id, since, limit, robot)
