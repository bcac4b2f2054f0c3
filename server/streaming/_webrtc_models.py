"""Remote stereo's settings, request models and frame chunk layout (no aiortc, no torch: cheap to import)."""

from __future__ import annotations

import struct
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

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
        default=10, ge=0, le=19,
        description="nice steps of the host's render thread: it yields the cores to the mapper's ingest "
        "(as the mapper's own background threads do; 0: the server's priority)",
    )  # fmt: skip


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
