"""Remote stereo (RSIS): ``POST /v1/webrtc/offer`` opens a WebRTC session (aiortc on the host, non-trickle
ICE: the answer carries every candidate; ``iceServers: []`` unless ``StereoSettings.ice_servers`` names
STUN/TURN servers). The client opens two data channels:

- ``ctl`` (reliable): in, ``PoseMessage`` (the head pose, both eyes); out, ``{"type": "frame", "frame",
  "pose", "render_ms", "bytes"}`` after each frame is sent, and ``{"type": "error", "message"}`` for a
  message it refuses.
- ``frames`` (unordered, no retransmits): per eye a JPEG in chunks of at most 64 KiB, each with a
  ``CHUNK`` header (frame id, pose id, eye, chunk index and count).

The host renders from the newest pose only (poses that arrive while it renders replace each other) and
skips a frame while the channel's ``bufferedAmount`` is above ``max_buffered``. Only the operator role may
open a session (it costs the host a render per frame); one token holds at most ``max_per_principal``.

Where the sessions live (``StereoSettings.render_in``): by default the peer connections and the renders
run in a render process of their own (``_render_proc``, ``_render_main``), which this route hands only
offers it admitted; ``"thread"`` keeps them in the server (a render thread and the event loop), as does a
store another process cannot open (in memory).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, FastAPI, Request

from .._auth import principal_from_header, require_role
from .._errors import TooManyError
from .._settings import Role
from ._webrtc_models import AnswerOut, OfferIn, StereoSettings, process_url

router = APIRouter(tags=["stream"])


def _sessions(app: FastAPI) -> set[Any]:
    s: set[Any] | None = getattr(app.state, "stereo_sessions", None)
    if s is None:
        s = app.state.stereo_sessions = set()
    return s


async def close_stereo_sessions(app: FastAPI) -> int:
    """Close every remote-stereo session of ``app`` (the app's shutdown): their render loops, expiry timers
    and peer connections. Returns how many were open."""
    sessions = _sessions(app)
    open_now = list(sessions)
    sessions.clear()
    for s in open_now:
        await s.close()
    renderer = getattr(app.state, "stereo_renderer", None)
    if renderer is not None:
        renderer.close()
        app.state.stereo_renderer = None
    proc = getattr(app.state, "stereo_process", None)
    if proc is not None:
        await proc.close()
        app.state.stereo_process = None
    return len(open_now)


@router.post("/v1/webrtc/offer", response_model=AnswerOut)
async def webrtc_offer(request: Request, offer: OfferIn) -> AnswerOut:
    """Open a remote-stereo session: the client's SDP offer (all its ICE candidates) -> the answer."""
    app = request.app
    principal = principal_from_header(request.headers.get("authorization"), app.state.settings.tokens)
    require_role(principal.role, Role.OPERATOR, action="open a remote-stereo session")
    settings: StereoSettings = getattr(app.state, "stereo_settings", None) or StereoSettings()
    sessions = _sessions(app)
    if len(sessions) >= settings.max_sessions:
        raise TooManyError(f"the host renders for at most {settings.max_sessions} remote-stereo sessions")
    if sum(1 for s in sessions if s.principal == principal.id) >= settings.max_per_principal:
        raise TooManyError(f"one token may hold at most {settings.max_per_principal} remote-stereo sessions")
    if offer.session_id is not None:
        app.state.sessions.check_read(principal, offer.session_id, operator_may=True)
    from ._overlays import gather, new_trail

    ctx, trail = app.state.ctx, new_trail()
    url = process_url(ctx.store) if settings.render_in == "process" else None
    if url is not None:  # the peer and the eyes in the render process (started on the first offer)
        from ._render_proc import RenderProcess

        proc = getattr(app.state, "stereo_process", None)
        if proc is None:
            scene_id = app.state.settings.tools.scene_id
            proc = app.state.stereo_process = RenderProcess(url, scene_id, settings, sessions)
        proc.db_url = url  # read when it (re)starts
        _, sdp = await proc.open(offer.sdp, principal.id, lambda q: gather(ctx, offer.session_id, trail, q))
        return AnswerOut(sdp=sdp)
    # aiortc and the renderer (torch) load on the first offer: a server nobody asks for stereo never pays
    from ._rtc import open_session
    from ._stereo import PoseMessage, StereoRenderer, beacon_link

    renderer = getattr(app.state, "stereo_renderer", None)
    if renderer is None:
        renderer = app.state.stereo_renderer = StereoRenderer(
            ctx.store, app.state.settings.tools.scene_id, settings.eye_width, settings.eye_height,
            settings.jpeg_quality, settings.render_nice, beacon_link(settings), settings.mesh_cell_m,
        )  # fmt: skip

    def overlays(pose: PoseMessage) -> Any:
        return gather(ctx, offer.session_id, trail, pose.quality)

    _, sdp = await open_session(offer.sdp, renderer, settings, principal.id, sessions, overlays)
    return AnswerOut(sdp=sdp)
