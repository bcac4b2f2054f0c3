"""Building a ``Resolution``: the three modes over a lineage index and an object lookup.

Pure: the store passes its lineage index, ``object_at(id, version)`` (its cached or indexed
lookup) and a check that the reference's snapshot is still retained (for ``frozen``).
"""

from __future__ import annotations

from collections.abc import Callable

from ._lineage import LineageIndex, follow_causal
from ._models import ObjectStatus, SceneObject
from ._resolve import Resolution, ResolveMode, ResolveStatus

ObjectAt = Callable[[int, int], SceneObject | None]


def resolve_reference(
    idx: LineageIndex,
    object_id: int,
    at_version: int,
    mode: ResolveMode,
    a: int,
    object_at: ObjectAt,
    check_frozen_version: Callable[[], None],
) -> Resolution:
    """Resolve a reference to ``object_id`` made at ``at_version`` against version ``a``
    (``1 <= at_version <= a``; ``idx`` holds every event of versions ``<= a`` at least)."""
    base = {"requested_id": object_id, "mode": mode, "reference_version": at_version}
    first = idx.first_version.get(object_id)
    if first is None or first > at_version:
        return Resolution(
            **base,
            read_version=at_version if mode is ResolveMode.FROZEN else a,
            status=ResolveStatus.UNKNOWN,
            chain=(object_id,),
            reason=f"id {object_id} did not exist at or before version {at_version}",
        )
    if mode is ResolveMode.FROZEN:
        check_frozen_version()
        obj = object_at(object_id, at_version)
        if obj is None:
            return Resolution(
                **base,
                read_version=at_version,
                status=ResolveStatus.DANGLING,
                chain=(object_id,),
                reason=f"id {object_id} is not in the snapshot of version {at_version}",
            )
        return Resolution(
            **base,
            read_version=at_version,
            status=ResolveStatus.RESOLVED,
            resolved_id=object_id,
            chain=(object_id,),
            object=obj,
            reason=f"as it was at version {at_version} (status {obj.status.value})",
        )
    if mode is ResolveMode.LATEST:
        obj = object_at(object_id, a)
        if obj is None or obj.status is not ObjectStatus.ACTIVE:
            why = "not in" if obj is None else f"{obj.status.value} in"
            return Resolution(
                **base,
                read_version=a,
                status=ResolveStatus.DANGLING,
                chain=(object_id,),
                object=obj,
                reason=f"id {object_id} is {why} version {a}",
            )
        return Resolution(
            **base,
            read_version=a,
            status=ResolveStatus.RESOLVED,
            resolved_id=object_id,
            chain=(object_id,),
            object=obj,
        )
    path = follow_causal(idx, object_id, at_version, a)
    if len(path.terminals) > 1:
        return Resolution(
            **base,
            read_version=a,
            status=ResolveStatus.AMBIGUOUS,
            via_merge=path.via_merge,
            chain=path.chain,
            candidates=path.terminals,
            reason=f"id {object_id} was split; candidates {list(path.terminals)}",
        )
    (tid,) = path.terminals
    obj = object_at(tid, a)
    if obj is None or obj.status is not ObjectStatus.ACTIVE:
        why = "not in" if obj is None else f"{obj.status.value} in"
        return Resolution(
            **base,
            read_version=a,
            status=ResolveStatus.DANGLING,
            via_merge=path.via_merge,
            chain=path.chain,
            object=obj,
            reason=f"lineage ends at id {tid}, which is {why} version {a}",
        )
    return Resolution(
        **base,
        read_version=a,
        status=ResolveStatus.RESOLVED,
        resolved_id=tid,
        via_merge=path.via_merge,
        chain=path.chain,
        object=obj,
        reason=f"followed merges {' -> '.join(map(str, path.chain))}" if path.via_merge else "",
    )
