"""Canonical JSON of objects and snapshots, and the decoder used by the store.

``object_json`` is the canonical form the store hashes to decide whether an object changed
(pydantic dumps fields in declaration order, so equal objects give equal bytes). ``decode_object``
turns a stored row back into a ``SceneObject``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import pydantic

from ._errors import SnapshotValidationError
from ._models import (
    MergeEvent,
    SceneModel,
    SceneObject,
    SplitEvent,
)

HEADER_EXCLUDE = frozenset({"objects", "merges", "splits"})


def object_json(obj: SceneObject) -> str:
    """The canonical JSON of one object (compact, declaration order)."""
    return obj.model_dump_json()


def state_hash(state_json: str) -> str:
    """A 128-bit hex digest of a canonical JSON string."""
    return hashlib.blake2b(state_json.encode(), digest_size=16).hexdigest()


def header_json(snapshot: SceneModel) -> str:
    """The snapshot without its objects and lineage (stored once per version)."""
    return snapshot.model_dump_json(exclude=set(HEADER_EXCLUDE))


def decode_object(state_json: str) -> SceneObject:
    """Decode a stored object row (pydantic's Rust JSON parser plus the model's validators).

    A hand-rolled trusted constructor over ``json.loads`` was measured slower than this on the
    2-core machine, so rows are validated on the way out too; the store caches decoded rows by
    row id (rows are immutable), which is what makes repeated reads cheap.
    """
    return SceneObject.model_validate_json(state_json)


def assemble_snapshot(
    header: str,
    objects: tuple[SceneObject, ...],
    merges: tuple[MergeEvent, ...],
    splits: tuple[SplitEvent, ...],
) -> SceneModel:
    """Rebuild a snapshot from its stored header and parts (header validated, parts trusted)."""
    base = SceneModel.model_validate_json(header)
    return base.model_copy(update={"objects": objects, "merges": merges, "splits": splits})


def canonical_snapshot(snapshot: SceneModel) -> SceneModel:
    """The form the store returns: objects sorted by id, lineage in (version, given order)."""
    objs = tuple(sorted(snapshot.objects, key=lambda o: o.id))
    merges = tuple(sorted(snapshot.merges, key=lambda m: m.version))
    splits = tuple(sorted(snapshot.splits, key=lambda s: s.version))
    return snapshot.model_copy(update={"objects": objs, "merges": merges, "splits": splits})


def parse_snapshot(data: SceneModel | Mapping[str, Any] | str | bytes) -> SceneModel:
    """Validate a snapshot given as a model, a mapping or JSON text.

    Raises ``SnapshotValidationError`` whose ``field`` is the dotted path of the first error.
    """
    if isinstance(data, SceneModel):
        return data
    try:
        if isinstance(data, str | bytes):
            return SceneModel.model_validate_json(data)
        return SceneModel.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in err["loc"]).replace(".[", "[")
        msg = str(err["msg"])
        # model validators report "field: reason" themselves
        if ": " in msg and msg.startswith("Value error, "):
            inner = msg.removeprefix("Value error, ")
            head, _, reason = inner.partition(": ")
            if head and " " not in head:
                loc = f"{loc}.{head}" if loc else head
                msg = reason
        raise SnapshotValidationError(msg, field=loc or "snapshot") from exc
