"""The session tools: highlights, viewpoint, memory. They never move the robot."""

from __future__ import annotations

from scene_model import MemoryKind, MemoryRecordIn, StoreRuntimeError

from ._args import ForgetArgs, HighlightObjectsArgs, RememberArgs, SetViewpointArgs
from ._convert import memory_item
from ._errors import OutOfBoundsError, StoreFailureError, ToolArgumentError, UnknownMemoryError
from ._registry import ToolKind, tool
from ._results import ForgetResult, HighlightResult, RememberResult, ViewpointResult
from ._safety import inside_bounds
from ._scope import CallScope
from ._types import ResolvedRef


@tool(ToolKind.SESSION, HighlightObjectsArgs, HighlightResult, idempotent=True)
def highlight_objects(scope: CallScope, a: HighlightObjectsArgs) -> HighlightResult:
    """Highlight objects for everyone in this session (headset, browser, agent): 'set' replaces the
    highlighted set, 'add' extends it, 'clear' empties it. Absorbed ids highlight their survivor."""
    view = scope.view
    refs: list[ResolvedRef] = []
    ids: list[int] = []
    for i, oid in enumerate(a.object_ids):  # resolve everything first: a bad id changes nothing
        obj, ref = scope.ctx.resolve(view, oid, field=f"object_ids.{i}")
        refs.append(ref)
        ids.append(obj.id)
    s = scope.session
    with s.lock:
        if a.mode == "clear":
            s.highlights = []
        elif a.mode == "set":
            s.highlights = list(dict.fromkeys(ids))
        else:
            s.highlights = list(dict.fromkeys([*s.highlights, *ids]))
        current = list(s.highlights)
    scope.ctx.events.publish(
        "highlights", {"object_ids": current, "scene_version": view.version}, scope.session_id
    )
    return HighlightResult(scene_version=view.version, highlighted=current, refs=refs)


@tool(ToolKind.SESSION, SetViewpointArgs, ViewpointResult, idempotent=True)
def set_viewpoint(scope: CallScope, a: SetViewpointArgs) -> ViewpointResult:
    """Point the session's shared view at an object (its centroid) or at a point in the map."""
    view = scope.view
    ref = None
    if a.object_id is not None:
        obj, ref = scope.ctx.resolve(view, a.object_id)
        target = list(obj.centroid)
    else:
        assert a.point is not None
        if not inside_bounds(a.point[0], a.point[1], view.scene):
            raise OutOfBoundsError(f"({a.point[0]:.2f}, {a.point[1]:.2f}) is outside the map", field="point")
        target = list(a.point)
    s = scope.session
    with s.lock:
        s.look_at = target
        s.look_at_object = ref.resolved_id if ref else None
    scope.ctx.events.publish(
        "viewpoint",
        {"look_at": target, "object_id": s.look_at_object, "scene_version": view.version},
        scope.session_id,
    )
    return ViewpointResult(scene_version=view.version, look_at=target, ref=ref)


@tool(ToolKind.SESSION, RememberArgs, RememberResult, idempotent=False)
def remember(scope: CallScope, a: RememberArgs) -> RememberResult:
    """Remember an annotation: on an object ('the left drawer sticks'), on a point, or as a named
    place ('the charging dock' at a point or at an object). Persisted in the Scene Model store."""
    view = scope.view
    ref = None
    point = None
    object_id = None
    if a.object_id is not None:
        obj, ref = scope.ctx.resolve(view, a.object_id)
        object_id = obj.id
        point = obj.centroid
    elif a.point is not None:
        if not inside_bounds(a.point[0], a.point[1], view.scene):
            raise OutOfBoundsError(f"({a.point[0]:.2f}, {a.point[1]:.2f}) is outside the map", field="point")
        point = (a.point[0], a.point[1], a.point[2])
    else:
        raise ToolArgumentError(
            "remember needs an object_id, a point, or a place with either", field="object_id"
        )
    kind = MemoryKind.PLACE if a.place else (MemoryKind.OBJECT if object_id is not None else MemoryKind.POINT)
    rec_in = MemoryRecordIn(
        session_id=scope.session_id,
        kind=kind,
        text=a.text,
        object_id=object_id,
        point=point,
        name=a.place,
        scene_version=view.version,
    )
    try:
        rec = scope.ctx.store.remember(rec_in)
    except StoreRuntimeError as exc:
        raise StoreFailureError(f"the memory store failed: {exc.reason}") from exc
    finally:
        scope.ctx.memory_changed()
    item = memory_item(rec)
    scope.ctx.events.publish("memory", {"added": item.model_dump(mode="json")}, scope.session_id)
    return RememberResult(memory=item, ref=ref)


@tool(ToolKind.SESSION, ForgetArgs, ForgetResult, idempotent=True)
def forget(scope: CallScope, a: ForgetArgs) -> ForgetResult:
    """Forget one annotation by memory_id, every annotation on an object, or a named place."""
    ctx = scope.ctx
    if a.memory_id is not None:
        ids = [a.memory_id]
        field = "memory_id"
    elif a.object_id is not None:
        obj, _ = ctx.resolve(scope.view, a.object_id)
        want = {obj.id, a.object_id}
        ids = [r.id for r in ctx._recall() if r.object_id in want and r.kind is not MemoryKind.PLACE]
        field = "object_id"
    else:
        assert a.place is not None
        name = a.place.strip().lower()
        ids = [r.id for r in ctx._recall() if r.name is not None and r.name.strip().lower() == name]
        field = "place"
    try:
        done = [i for i in ids if ctx.store.forget(i)]
    except StoreRuntimeError as exc:
        raise StoreFailureError(f"the memory store failed: {exc.reason}") from exc
    finally:
        ctx.memory_changed()
    if not done:
        raise UnknownMemoryError("nothing remembered matches", field=field)
    ctx.events.publish("memory", {"forgotten": done}, scope.session_id)
    return ForgetResult(forgotten=done)


TOOLS = (highlight_objects, set_viewpoint, remember, forget)
