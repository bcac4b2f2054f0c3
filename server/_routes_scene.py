"""``GET /v1/scene`` and ``GET /v1/scene/objects/{id}``: the Scene Model as the tools read it."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import Response

from tools import ToolContext

from ._deps import RoleDep

router = APIRouter(tags=["scene"])


@router.get("/v1/scene")
def get_scene(
    request: Request, role: RoleDep, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None
) -> Response:
    """The latest Scene Model (with the robot's current pose), or the one at ``version``."""
    ctx: ToolContext = request.app.state.ctx
    scene = ctx.scene_with_robot() if version is None else ctx.view(version).scene
    return Response(content=scene.model_dump_json(), media_type="application/json")


@router.get("/v1/scene/objects/{object_id}")
def get_object(
    request: Request,
    role: RoleDep,
    object_id: Annotated[int, Path(ge=0, le=2**31 - 1)],
    version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
) -> dict[str, Any]:
    """One object, resolved through the merge lineage (an absorbed id returns its survivor)."""
    ctx: ToolContext = request.app.state.ctx
    obj, ref = ctx.resolve(ctx.view(version), object_id)
    return {"ref": ref.model_dump(mode="json"), "object": obj.model_dump(mode="json")}
