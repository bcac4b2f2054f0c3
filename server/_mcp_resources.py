"""The Scene Model as MCP resources: stable ``cogreal://`` URIs, JSON bodies, paging, typed errors.

URIs (``{scene_id}`` is the server's scene, ``ServerSettings.tools.scene_id``):

- ``cogreal://scenes/{scene_id}/latest``: the newest snapshot (robot pose filled in), objects paged;
- ``cogreal://scenes/{scene_id}/versions/{version}``: one published version exactly as stored;
- ``cogreal://scenes/{scene_id}/objects/{object_id}``: one object on the newest map, resolved through
  the merge lineage, with its lineage (its stored states, merges into and out of it, splits);
- ``cogreal://scenes/{scene_id}/quality``: the quality report (worst objects and floor regions).

Snapshot bodies carry at most ``PAGE_SIZE`` objects; ``page.next`` is the URI of the next page, pinned
to the same version (``.../versions/{version}?offset=N``) so that a client pages one consistent map.
Every bad URI is an ``MCPError``: -32602 (invalid params) for a malformed one, -32002 (resource not
found, the code the MCP spec names) for an unknown scene, version or object; ``data`` is the typed
payload (``error``, ``message``, ``field``, ``uri``)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any, Literal

import mcp_types as mt
from mcp.shared.exceptions import MCPError

from scene_model import SceneModel
from tools import ToolContext, ToolError, ToolRuntimeError, execute

RESOURCE_NOT_FOUND = -32002
MIME = "application/json"
PAGE_SIZE = 200
LIST_PAGE = 100
_MAX_INT = 2**31 - 1

Kind = Literal["latest", "version", "object", "quality"]

_URI = re.compile(
    r"^cogreal://scenes/(?P<sid>[^/?#]{1,200})/"
    r"(?:(?P<latest>latest)|(?P<quality>quality)|versions/(?P<version>[^/?#]*)|objects/(?P<object>[^/?#]*))"
    r"(?:\?offset=(?P<offset>[^&#]*))?$"
)

TEMPLATES = (
    mt.ResourceTemplate(
        uri_template="cogreal://scenes/{scene_id}/versions/{version}",
        name="scene-version",
        title="Scene Model at a version",
        description="One published version of the Scene Model, exactly as stored (objects paged: follow "
        "page.next).",
        mime_type=MIME,
    ),
    mt.ResourceTemplate(
        uri_template="cogreal://scenes/{scene_id}/objects/{object_id}",
        name="scene-object",
        title="Object with lineage",
        description="One object on the newest map, resolved through the merge lineage (an absorbed id "
        "gives its survivor), with its stored states, merges and splits.",
        mime_type=MIME,
    ),
)


@dataclass(frozen=True)
class SceneURI:
    scene_id: str
    kind: Kind
    version: int | None = None
    object_id: int | None = None
    offset: int = 0


def resource_error(code: int, error: str, message: str, uri: str, field: str | None = None) -> MCPError:
    return MCPError(code, message, {"error": error, "message": message, "field": field, "uri": uri})


def _int(text: str, uri: str, field: str, minimum: int) -> int:
    if not text.isdigit() or len(text) > 10 or not minimum <= int(text) <= _MAX_INT:
        raise resource_error(
            mt.INVALID_PARAMS,
            "invalid_uri",
            f"{field} must be an integer in [{minimum}, {_MAX_INT}], got {text!r}",
            uri,
            field,
        )
    return int(text)


def parse_uri(uri: str) -> SceneURI:
    """The parts of a ``cogreal://`` URI; -32602 for anything else."""
    m = _URI.match(uri) if len(uri) <= 1000 else None
    if m is None:
        raise resource_error(
            mt.INVALID_PARAMS,
            "invalid_uri",
            "not a resource of this server: expected cogreal://scenes/{scene_id}/latest, /quality, "
            "/versions/{version} or /objects/{object_id}",
            uri[:200],
            "uri",
        )
    offset = _int(m["offset"], uri, "offset", 0) if m["offset"] is not None else 0
    sid = m["sid"]
    if m["latest"]:
        return SceneURI(sid, "latest", offset=offset)
    if m["quality"]:
        return SceneURI(sid, "quality")
    if m["version"] is not None:
        return SceneURI(sid, "version", version=_int(m["version"], uri, "version", 1), offset=offset)
    return SceneURI(sid, "object", object_id=_int(m["object"], uri, "object_id", 0))


def latest_uri(scene_id: str) -> str:
    return f"cogreal://scenes/{scene_id}/latest"


def quality_uri(scene_id: str) -> str:
    return f"cogreal://scenes/{scene_id}/quality"


def object_uri(scene_id: str, object_id: int) -> str:
    return f"cogreal://scenes/{scene_id}/objects/{object_id}"


def version_uri(scene_id: str, version: int) -> str:
    return f"cogreal://scenes/{scene_id}/versions/{version}"


class SceneResources:
    """Reads and lists the resources of one ``ToolContext``'s scene (blocking: call from a thread)."""

    def __init__(self, ctx: ToolContext) -> None:
        self.ctx = ctx

    @property
    def scene_id(self) -> str:
        return self.ctx.config.scene_id

    def check(self, uri: str) -> SceneURI:
        """Parse ``uri`` and check that what it names exists now (for subscribe and read)."""
        parsed = parse_uri(uri)
        if parsed.scene_id != self.scene_id:
            raise resource_error(
                RESOURCE_NOT_FOUND,
                "unknown_scene",
                f"unknown scene {parsed.scene_id!r}; this server serves {self.scene_id!r}",
                uri,
                "scene_id",
            )
        if parsed.kind == "version":
            assert parsed.version is not None
            if parsed.version not in self._versions(uri):
                raise resource_error(
                    RESOURCE_NOT_FOUND,
                    "unknown_version",
                    f"version {parsed.version} of scene {self.scene_id!r} does not exist (or was compacted)",
                    uri,
                    "version",
                )
        elif parsed.kind == "object":
            assert parsed.object_id is not None
            self._call(uri, lambda: self.ctx.resolve(self.ctx.view(), parsed.object_id or 0))
        return parsed

    def _versions(self, uri: str) -> list[int]:
        return list(self._call(uri, lambda: self.ctx.store.versions(self.scene_id)))

    def _call(self, uri: str, fn: Any) -> Any:
        try:
            return fn()
        except (ToolError, ToolRuntimeError) as exc:
            payload = exc.to_payload()
            code = RESOURCE_NOT_FOUND if exc.http_status in (404, 409) else mt.INVALID_PARAMS
            if isinstance(exc, ToolRuntimeError):
                code = mt.INTERNAL_ERROR
            raise MCPError(code, payload["message"], {**payload, "uri": uri}) from exc

    # -- read ----------------------------------------------------------------------------------
    def read(self, uri: str) -> mt.ReadResourceResult:
        parsed = self.check(uri)
        body: dict[str, Any]
        if parsed.kind == "latest":
            scene = self._call(uri, self.ctx.scene_with_robot)
            body = _paged(scene, parsed.offset, self.scene_id)
        elif parsed.kind == "version":
            scene = self._call(uri, lambda: self.ctx.view(parsed.version).scene)
            body = _paged(scene, parsed.offset, self.scene_id)
        elif parsed.kind == "quality":
            body = self._call(uri, lambda: execute(self.ctx, "quality_report", {}).model_dump(mode="json"))
        else:
            body = self._call(uri, lambda: self.object_body(parsed.object_id or 0))
        text = json.dumps(body, separators=(",", ":"))
        return mt.ReadResourceResult(contents=[mt.TextResourceContents(uri=uri, mime_type=MIME, text=text)])

    def object_body(self, object_id: int) -> dict[str, Any]:
        view = self.ctx.view()
        obj, ref = self.ctx.resolve(view, object_id)
        sid = self.scene_id
        store = self.ctx.store
        merges = store.merges_since(0, sid)
        splits = store.splits_since(0, sid)
        ids = {object_id, obj.id}
        history = [
            {"valid_from": a, "valid_to": b, "status": s.status.value, "label": s.label}
            for a, b, s in store.object_history(obj.id, sid)
        ]
        return {
            "scene_id": sid,
            "scene_version": view.version,
            "ref": ref.model_dump(mode="json"),
            "object": obj.model_dump(mode="json"),
            "lineage": {
                "history": history,
                "absorbed": [m.model_dump(mode="json") for m in merges if m.survivor_id in ids],
                "merged_into": [m.model_dump(mode="json") for m in merges if m.absorbed_id in ids],
                "splits": [
                    s.model_dump(mode="json")
                    for s in splits
                    if s.source_id in ids or any(r in ids for r in s.result_ids)
                ],
            },
        }

    # -- list ----------------------------------------------------------------------------------
    def list(self, cursor: str | None) -> mt.ListResourcesResult:
        start = 0
        if cursor is not None:
            if not cursor.isdigit() or len(cursor) > 9:
                raise MCPError(
                    mt.INVALID_PARAMS,
                    f"invalid cursor {cursor[:50]!r}",
                    {"error": "invalid_cursor", "message": "invalid cursor", "field": "cursor"},
                )
            start = int(cursor)
        sid = self.scene_id
        items: list[mt.Resource] = []
        try:
            view = self.ctx.view()
        except ToolError:
            view = None  # nothing published yet: no resources (list_changed tells when they appear)
        if view is not None:
            items.append(
                mt.Resource(
                    uri=latest_uri(sid),
                    name=f"{sid}-latest",
                    title=f"Scene {sid}: newest Scene Model",
                    description=f"The newest Scene Model of scene {sid!r} (version {view.version}, "
                    f"{len(view.scene.objects)} objects; objects paged, follow page.next). Subscribe for "
                    "every new version.",
                    mime_type=MIME,
                )
            )
            items.append(
                mt.Resource(
                    uri=quality_uri(sid),
                    name=f"{sid}-quality",
                    title=f"Scene {sid}: reconstruction quality",
                    description="Objects and floor regions whose rendering quality or coverage is poor.",
                    mime_type=MIME,
                )
            )
            for o in view.scene.objects:
                if o.status.value != "active":
                    continue
                items.append(
                    mt.Resource(
                        uri=object_uri(sid, o.id),
                        name=f"{sid}-object-{o.id}",
                        title=f"{o.label} #{o.id}",
                        description=f"Object {o.id} ({o.label}) with its merge lineage.",
                        mime_type=MIME,
                    )
                )
        page = items[start : start + LIST_PAGE]
        nxt = str(start + LIST_PAGE) if start + LIST_PAGE < len(items) else None
        return mt.ListResourcesResult(resources=page, next_cursor=nxt)


def _paged(scene: SceneModel, offset: int, scene_id: str) -> dict[str, Any]:
    data = scene.model_dump(mode="json")
    objects = data.pop("objects")
    total = len(objects)
    end = offset + PAGE_SIZE
    data["objects"] = objects[offset:end]
    data["page"] = {
        "offset": offset,
        "limit": PAGE_SIZE,
        "total": total,
        "next": f"{version_uri(scene_id, scene.version)}?offset={end}" if end < total else None,
    }
    return data
