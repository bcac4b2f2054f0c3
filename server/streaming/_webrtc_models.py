"""Remote stereo's settings, request models and frame chunk layout (no aiortc, no torch: cheap to import)."""

from __future__ import annotations

import struct
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .._errors import ServerError

CHUNK = struct.Struct("<IIBBBB")  # frame id, pose id, eye (0 left, 1 right), chunk, chunks, reserved
MAX_MESSAGE = 64 * 1024


class StereoSettings(BaseModel):
    """Remote stereo's limits (data; ``app.state.stereo_settings`` overrides the defaults)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    eye_width: int = Field(default=256, ge=32, le=2048)
    eye_height: int = Field(default=256, ge=32, le=2048)
    jpeg_quality: int = Field(default=80, ge=10, le=100)
    ice_servers: list[str] = Field(default_factory=list, description="stun:/turn: URLs; none by default")
    max_sessions: int = Field(default=4, ge=1)
    max_per_principal: int = Field(default=2, ge=1)
    max_buffered: int = Field(default=1_000_000, ge=65536, description="bytes queued before frames skip")
    connect_timeout_s: float = Field(default=30.0, gt=0, description="a session not connected by then closes")
    render_nice: int = Field(
        default=19, ge=0, le=19,
        description="nice steps of the host's render process (or thread): below the mapper's ingest and "
        "below its own background work (the optimiser, the semantic layer: 10 steps down), so on a host "
        "that maps the eyes take what the map leaves (0: the server's priority)",
    )  # fmt: skip
    max_fps: float | None = Field(
        default=None, gt=0, le=240, allow_inf_nan=False,
        description="at most this many frames a second per session (None: as fast as the host renders): "
        "on a host that also maps, the eyes' CPU is what the mapper's ingest loses",
    )  # fmt: skip
    mesh_cell_m: float | None = Field(
        default=None, gt=0, le=1.0, allow_inf_nan=False,
        description="the eyes draw the TSDF mesh at this level of detail: its vertices clustered on a grid of "
        "this many metres, once per mesh version (None: every triangle the mapper wrote)",
    )  # fmt: skip
    render_idle: bool = Field(
        default=False,
        description="the render process under SCHED_IDLE (Linux): it runs only on a core nothing else wants, "
        "so a mapper on the host loses no CPU time to it, and the eyes starve on a busy host",
    )
    render_in: Literal["process", "thread"] = Field(
        default="process",
        description="process: the peer connections and the eyes' renders live in a child process of their "
        "own (the server's GIL stays the mapper's); thread: in the server (a store without a URL, e.g. "
        "in memory, always renders here)",
    )  # fmt: skip
    ingest_beacon: str | None = Field(
        default=None, min_length=1, max_length=4096,
        description="path of the live mapper's IngestBeacon (mapper._beacon; cogreal demo sets it): each "
        "stage of an eye waits while the mapper works on a frame, so the eyes render between frames and "
        "the mapper's ingest keeps its CPU (None: no waiting)",
    )  # fmt: skip
    beacon_max_wait_s: float = Field(
        default=0.1, ge=0.0, le=2.0, allow_inf_nan=False,
        description="the longest one stage waits for the mapper (a mapper that never leaves a frame still "
        "lets the eyes render a stage this often)",
    )  # fmt: skip
    start_timeout_s: float = Field(default=180.0, gt=0, description="the render process's start (imports)")
    overlay_period_s: float = Field(
        default=0.1, gt=0, le=5.0, description="how often the server sends a session's overlays (if changed)"
    )


class StereoUnavailableError(ServerError):
    """The render process is not there (it failed to start, or died while answering); the next offer
    starts a fresh one."""

    code = "stereo_unavailable"
    http_status = 503


class OfferIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sdp: str = Field(min_length=1, max_length=100_000)
    type: Literal["offer"]
    session_id: str | None = Field(
        default=None, min_length=1, max_length=200,
        description="the agent session whose highlights and proposals the host draws (read access needed)",
    )  # fmt: skip

    @model_validator(mode="after")
    def _data_channels(self) -> OfferIn:
        if (
            not self.sdp.startswith("v=0")
            or "m=application" not in self.sdp
            or "webrtc-datachannel" not in self.sdp
        ):
            raise ValueError(
                "sdp must be an SDP offer with a data-channel section (m=application ... webrtc-datachannel)"
            )
        return self


class AnswerOut(BaseModel):
    sdp: str
    type: Literal["answer"] = "answer"


def process_url(store: object) -> str | None:
    """The URL another process opens ``store`` with, or None when there is none (a store in memory)."""
    url = getattr(store, "url", None)
    if not isinstance(url, str) or ":memory:" in url or url.rstrip("/") in ("sqlite:", "sqlite:/"):
        return None
    return url
