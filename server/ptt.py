"""Push-to-talk: ``POST /v1/ptt``, one spoken or typed request -> decision, effect, reply, latency.

Two body forms:

* JSON (``application/json``): ``PTTRequest`` (transcript, ray, selection, image, session id);
* multipart form (``multipart/form-data``): fields ``transcript`` or a file ``audio``; ``ray`` as
  ``ox,oy,oz,dx,dy,dz``; ``selected_ids`` as ``1,2``; ``session_id``; an optional ``image`` file.

Audio is decoded and checked first (empty, not audio, longer than 30 s, shorter than 0.2 s, silent:
a 422 naming ``audio``, nothing routed), then transcribed off the event loop by the embedded
faster-whisper model (the default; its prompt names the live map's labels and places), or by an
OpenAI-compatible ``/v1/audio/transcriptions`` endpoint when ``COGREAL_ASR_URL`` is set. A transcript
with no words answers "I did not catch that" as a clarification.

Authorization is the REST and MCP one: the routed decision's tool goes through
``server._auth.require_tool`` before anything runs (a viewer's "send the robot to the sofa" is a 403
naming ``navigate_to``, with nothing staged), the session is claimed for the caller's token (another
token's session is a 403), and only an operator's "yes" releases, and only the proposal of this
session that the operator was last shown.
"""

from __future__ import annotations

import base64
import time
from typing import Any

import anyio.to_thread
from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.datastructures import UploadFile

from router import (
    Agent,
    AgentResult,
    ASRError,
    AudioError,
    ClarifyDecision,
    ClarifyReason,
    Grounding,
    Ray,
    Router,
    RouterConfig,
    RouterInput,
    ValidationReport,
    Vocabulary,
    transcribe,
    vocabulary,
)
from tools import get_registry

from ._auth import principal_from_header, require_tool
from ._bounds import Coord
from ._errors import ServerError

router = APIRouter(tags=["push-to-talk"])


class PTTRequest(BaseModel):
    """The JSON body of ``POST /v1/ptt``."""

    model_config = ConfigDict(extra="forbid")

    transcript: str = Field(min_length=1, max_length=4000)
    ray: Ray | None = Field(default=None, description="controller ray, map frame")
    selected_ids: list[int] = Field(default_factory=list, max_length=500)
    point: tuple[Coord, Coord, Coord] | None = Field(default=None, description="a map point, metres")
    image: str | None = Field(
        default=None, max_length=4_000_000, description="viewport image, data URL or base64"
    )
    session_id: str = Field(default="default", min_length=1, max_length=200)
    scene_version: int | None = Field(default=None, ge=1)


class PTTResponse(BaseModel):
    transcript: str
    decision: dict[str, Any]
    stage: str
    fallback: str | None
    effect: dict[str, Any] | None
    error: dict[str, Any] | None
    proposal: dict[str, Any] | None
    gate: dict[str, Any] | None
    validation: dict[str, Any]
    reply: str
    latency_ms: dict[str, float] = Field(description="asr, route, validate, execute, total")


def _error(status: int, code: str, message: str, field: str | None = None) -> JSONResponse:
    return JSONResponse(
        status_code=status, content={"error": code, "message": message, "field": field, "issues": []}
    )


def _agent(request: Request) -> Agent:
    state = request.app.state
    agent: Agent | None = getattr(state, "ptt_agent", None)
    if agent is None:
        cfg: RouterConfig = state.router_config  # read once by create_app
        agent = Agent(Router(cfg, tools=state.ctx), state.ctx, gate=state.gate)
        state.ptt_agent = agent
    return agent


def _vocabulary(agent: Agent) -> Vocabulary:
    """The recogniser's vocabulary: the command words, the live map's object labels and named places."""
    ctx = agent.ctx
    try:
        labels = [o.label for o in ctx.view().scene.active_objects]
        places = [r.name or "" for r in ctx.places().values()]
    except Exception:  # no published version yet, or the store is down: the plain command prompt
        labels, places = [], []
    return vocabulary(labels, places)


def _has_words(text: str) -> bool:
    return any(ch.isalnum() for ch in text)


def _not_caught(text: str, asr_ms: float | None) -> JSONResponse:
    """ "I did not catch that": a clarification, never a tool call, when the audio held no words."""
    question = "I did not catch that. Could you say it again?"
    decision = ClarifyDecision(question=question, reason=ClarifyReason.NOT_UNDERSTOOD)
    out = PTTResponse(
        transcript=text,
        decision=decision.model_dump(mode="json"),
        stage="asr",
        fallback=None,
        effect=None,
        error=None,
        proposal=None,
        gate=None,
        validation=ValidationReport().model_dump(mode="json"),
        reply=question,
        latency_ms={"asr": asr_ms or 0.0},
    )
    return JSONResponse(content=out.model_dump(mode="json"))


def _parse_ray(text: str) -> Ray:
    parts = [float(p) for p in text.replace(" ", "").split(",") if p]
    if len(parts) != 6:
        raise ValueError("ray must be six numbers 'ox,oy,oz,dx,dy,dz'")
    return Ray(origin=(parts[0], parts[1], parts[2]), direction=(parts[3], parts[4], parts[5]))


async def _from_form(
    request: Request, agent: Agent
) -> tuple[PTTRequest | None, float | None, JSONResponse | None]:
    form = await request.form()
    try:
        return await _parse_form(form, agent)
    finally:
        await form.close()


async def _parse_form(form: Any, agent: Agent) -> tuple[PTTRequest | None, float | None, JSONResponse | None]:
    transcript = form.get("transcript")
    audio = form.get("audio")
    asr_ms: float | None = None
    if isinstance(audio, UploadFile):
        data = await audio.read()
        cfg = agent.router.config.asr

        def recognise() -> tuple[str, float]:
            vocab = _vocabulary(agent)  # reads the store: off the event loop too
            return transcribe(
                data,
                audio.filename or "audio.wav",
                cfg,
                content_type=audio.content_type or "audio/wav",
                prompt=vocab.prompt,
                words=vocab.words,
            )

        try:
            text, asr_ms = await anyio.to_thread.run_sync(recognise)
        except (AudioError, ASRError) as exc:  # each carries its code and status (422, 502, 503)
            return None, None, _error(exc.http_status, exc.code, exc.reason, "audio")
        except Exception as exc:  # a fault inside the ASR library answers 502; the server goes on
            return None, None, _error(502, "asr_failed", f"speech recognition failed: {exc}", "audio")
        if not _has_words(text):
            return None, asr_ms, _not_caught(text, asr_ms)
        transcript = text
    if not isinstance(transcript, str) or not transcript.strip():
        return (
            None,
            None,
            _error(422, "invalid_request", "send a 'transcript' field or an 'audio' file", "transcript"),
        )
    image = form.get("image")
    image_s: str | None = None
    if isinstance(image, UploadFile):
        raw = await image.read()
        image_s = f"data:{image.content_type or 'image/png'};base64," + base64.b64encode(raw).decode()
    elif isinstance(image, str) and image:
        image_s = image
    ray_s = form.get("ray")
    sel = form.get("selected_ids")
    try:
        ray = _parse_ray(ray_s) if isinstance(ray_s, str) and ray_s.strip() else None
    except (ValueError, ValidationError) as exc:
        return None, None, _error(422, "invalid_request", f"ray: {_first(exc)}", "ray")
    try:
        selected = [int(s) for s in sel.split(",") if s.strip()] if isinstance(sel, str) else []
    except ValueError:
        return (
            None,
            None,
            _error(422, "invalid_request", "selected_ids: comma-separated integers", "selected_ids"),
        )
    try:
        body = PTTRequest(
            transcript=transcript,
            ray=ray,
            selected_ids=selected,
            image=image_s,
            session_id=str(form.get("session_id") or "default"),
        )
    except ValidationError as exc:
        return None, None, _validation_error(exc)
    return body, asr_ms, None


def _first(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        e = exc.errors(include_url=False)[0]
        return f"{'.'.join(map(str, e['loc']))}: {e['msg']}"
    return str(exc)


def _validation_error(exc: ValidationError) -> JSONResponse:
    errs = exc.errors(include_url=False)
    issues = [
        {"field": ".".join(map(str, e["loc"])) or "body", "reason": e["msg"], "type": e["type"]} for e in errs
    ]
    first = issues[0]["field"] if issues else "body"
    msg = "; ".join(f"{i['field']}: {i['reason']}" for i in issues)
    return JSONResponse(
        status_code=422,
        content={"error": "invalid_request", "message": msg, "field": first, "issues": issues},
    )


@router.post(
    "/v1/ptt",
    response_model=PTTResponse,
    openapi_extra={
        "requestBody": {
            "content": {
                "application/json": {"schema": PTTRequest.model_json_schema()},
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "properties": {
                            "transcript": {"type": "string"},
                            "audio": {"type": "string", "format": "binary"},
                            "ray": {"type": "string", "description": "ox,oy,oz,dx,dy,dz"},
                            "selected_ids": {"type": "string", "description": "comma-separated ids"},
                            "image": {"type": "string", "format": "binary"},
                            "session_id": {"type": "string"},
                        },
                    }
                },
            },
            "required": True,
        }
    },
)
async def ptt(request: Request) -> JSONResponse:
    """Route one push-to-talk request (text or audio) and carry out its effect. Robot motion is only
    ever proposed; an operator's "yes" (or the proposals endpoint) releases it."""
    t0 = time.perf_counter()
    principal = principal_from_header(request.headers.get("authorization"), request.app.state.settings.tokens)
    role = principal.role
    agent = _agent(request)
    ctype = request.headers.get("content-type", "")
    asr_ms: float | None = None
    if ctype.startswith("multipart/form-data") or ctype.startswith("application/x-www-form-urlencoded"):
        body, asr_ms, err = await _from_form(request, agent)
        if err is not None:
            return err
        assert body is not None
    else:
        try:
            body = PTTRequest.model_validate_json(await request.body())
        except ValidationError as exc:
            return _validation_error(exc)
    sessions = request.app.state.sessions
    fresh = not sessions.check_read(principal, body.session_id)
    sessions.claim(principal, body.session_id, field="session_id")
    registry = get_registry()

    def authorize(tool: str) -> None:
        spec = registry.get(tool)
        if spec is not None:
            require_tool(role, tool, spec.kind)

    inp = RouterInput(
        utterance=body.transcript,
        grounding=Grounding(ray=body.ray, selected_ids=tuple(body.selected_ids), point=body.point),
        session_id=body.session_id,
        role=role.value,  # type: ignore[arg-type]
        image=body.image,
        scene_version=body.scene_version,
    )
    try:
        result: AgentResult = await anyio.to_thread.run_sync(
            lambda: agent.handle(inp, asr_ms=asr_ms, authorize=authorize)
        )
    except ServerError:
        if fresh:  # a refused request opens no session
            sessions.release(principal, body.session_id)
        raise
    lat = dict(result.latency_ms)
    lat["total"] = (time.perf_counter() - t0) * 1000
    out = PTTResponse(
        transcript=body.transcript,
        decision=result.decision.model_dump(mode="json"),
        stage=result.route.stage,
        fallback=result.route.fallback,
        effect=result.effect.model_dump(mode="json") if result.effect is not None else None,
        error=result.error,
        proposal=result.proposal.model_dump(mode="json") if result.proposal is not None else None,
        gate=result.gate.model_dump(mode="json") if result.gate is not None else None,
        validation=result.route.validation.model_dump(mode="json"),
        reply=result.reply,
        latency_ms=lat,
    )
    return JSONResponse(content=out.model_dump(mode="json"))
