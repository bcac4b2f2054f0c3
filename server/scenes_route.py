"""``GET /v1/scenes``: the scenes in the store (each with its newest version) and the one this server
serves (``cogreal serve --scene``; by default the store's only scene, else ``default``). Any role."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from ._auth import role_from_header

router = APIRouter(tags=["scene"])


def store_scenes(store: object) -> dict[str, int]:
    """The store's scenes and newest versions ({} for a store that cannot list them)."""
    scenes = getattr(store, "scenes", None)
    return dict(scenes()) if callable(scenes) else {}


def choose_scene(store: object, requested: str | None, fallback: str = "default") -> str:
    """``requested`` when given, else the store's only scene, else ``fallback``."""
    if requested:
        return requested
    known = store_scenes(store)
    return next(iter(known)) if len(known) == 1 else fallback


@router.get("/v1/scenes")
def list_scenes(request: Request) -> dict[str, Any]:
    state = request.app.state
    role_from_header(request.headers.get("authorization"), state.settings.tokens)
    known = store_scenes(state.ctx.store)
    served = state.settings.tools.scene_id
    return {
        "served": served,
        "scenes": [{"scene_id": k, "latest_version": v, "served": k == served} for k, v in known.items()],
    }
