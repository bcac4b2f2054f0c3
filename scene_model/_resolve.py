"""Types for resolving an object reference through merge lineage (see ``SceneStore.resolve``)."""

from __future__ import annotations

from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field

from ._models import SceneObject


class ResolveMode(StrEnum):
    FROZEN = "frozen"  # the object as it was at the reference's version
    LATEST = "latest"  # the id looked up in the version resolved against; an absorbed id dangles
    CAUSAL = "causal"  # follow merges published at or before the version resolved against


class ResolveStatus(StrEnum):
    RESOLVED = "resolved"  # ``resolved_id`` is an object that exists (and is active for latest/causal)
    DANGLING = (
        "dangling"  # the id exists but is absorbed/removed and cannot be followed (latest mode, or removed)
    )
    AMBIGUOUS = "ambiguous"  # a split: ``candidates`` lists the possible successors; never a silent pick
    UNKNOWN = "unknown"  # the id never existed at or before the version asked about


class Resolution(BaseModel):
    model_config = ConfigDict(frozen=True)

    requested_id: int
    mode: ResolveMode
    reference_version: int = Field(description="version at which the reference was made")
    read_version: int = Field(description="version the lookup was answered from")
    status: ResolveStatus
    resolved_id: int | None = None
    via_merge: bool = False
    chain: tuple[int, ...] = Field(default=(), description="ids visited, requested first, resolved last")
    candidates: tuple[int, ...] = ()
    object: SceneObject | None = None
    reason: str = ""
