"""``/healthz`` and the OAuth protected-resource metadata (RFC 9728) of ``/mcp``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from ._mcp_discovery import protected_resource_metadata

router = APIRouter(tags=["meta"])


@router.get("/.well-known/oauth-protected-resource")
@router.get("/.well-known/oauth-protected-resource/mcp", include_in_schema=False)
def oauth_protected_resource(request: Request) -> JSONResponse:
    """OAuth 2.0 Protected Resource Metadata (RFC 9728) for /mcp (static bearer tokens: no issuer)."""
    return JSONResponse(protected_resource_metadata(request.scope), headers={"Cache-Control": "max-age=3600"})


@router.get("/healthz")
def healthz(request: Request) -> dict[str, Any]:
    """Liveness: the store answers, the robot gateway state, and whether the request path's models
    (embedded ASR, text embeddings) have finished loading."""
    state = request.app.state
    try:
        version = state.ctx.store.latest_version(state.settings.tools.scene_id)
        ok = True
    except Exception:  # a health probe reports, never raises
        version, ok = None, False
    models = state.models
    return {
        "ok": ok,
        "scene_version": version,
        "robot_connected": state.ctx.robot.state().connected,
        "models_ready": models.ready(),
        "models": {k: v.model_dump() for k, v in models.status().items()},
    }
