"""The messages between the server and its remote-stereo render process (``_render_proc`` /
``_render_main``): one JSON object per line, on the child's stdin (server -> render process) and on a
private copy of its stdout (render process -> server). ``sid`` is the server's number for a session.

Server -> render process: ``hello`` (first, once: the store to read, the settings), ``open`` (an offer's
SDP), ``overlays`` (a session's newest overlays, sent when they change), ``close``. End of input (the
server closed the pipe or died) makes the render process close its sessions and exit.

Render process -> server: ``ready`` (after ``hello``: store opened, renderer and aiortc loaded),
``answer`` / ``refused`` (to an ``open``), ``frames`` (a session's frame counter, at most a few times a
second), ``quality`` (the page asked for, or stopped asking for, quality colours), ``closed`` (a session
ended on that side: the peer failed, closed or never connected).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from ._overlays import Overlays
from ._webrtc_models import StereoSettings

Sid = Annotated[int, Field(ge=1)]


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Hello(_Msg):
    type: Literal["hello"] = "hello"
    db_url: str
    scene_id: str
    settings: StereoSettings


class Open(_Msg):
    type: Literal["open"] = "open"
    sid: Sid
    sdp: str = Field(max_length=100_000)


class SetOverlays(_Msg):
    type: Literal["overlays"] = "overlays"
    sid: Sid
    overlays: Overlays


class Close(_Msg):
    type: Literal["close"] = "close"
    sid: Sid


class Ready(_Msg):
    type: Literal["ready"] = "ready"
    pid: int
    device: str


class Answer(_Msg):
    type: Literal["answer"] = "answer"
    sid: Sid
    sdp: str


class Refused(_Msg):
    type: Literal["refused"] = "refused"
    sid: Sid
    message: str
    field: str | None = None


class Frames(_Msg):
    type: Literal["frames"] = "frames"
    sid: Sid
    frame_id: int
    skipped: int


class Quality(_Msg):
    type: Literal["quality"] = "quality"
    sid: Sid
    on: bool


class Closed(_Msg):
    type: Literal["closed"] = "closed"
    sid: Sid


ToRender = Annotated[Hello | Open | SetOverlays | Close, Field(discriminator="type")]
FromRender = Annotated[Ready | Answer | Refused | Frames | Quality | Closed, Field(discriminator="type")]
TO_RENDER: TypeAdapter[ToRender] = TypeAdapter(ToRender)
FROM_RENDER: TypeAdapter[FromRender] = TypeAdapter(FromRender)


def line(msg: _Msg) -> bytes:
    return msg.model_dump_json().encode() + b"\n"
