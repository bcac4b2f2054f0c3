"""What a read tool answered, from its typed result: the objects it names, in its order, and the
number it states. The scorer checks these against the case's ``result_*`` fields (computed by the
corpus from the scene, never from the router)."""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import BaseModel

from tools import (
    DescribeObjectResult,
    FindObjectsResult,
    ListObjectsResult,
    QualityReportResult,
    RecallResult,
    SceneSummaryResult,
    SpatialQueryResult,
)


@dataclass(frozen=True)
class Answer:
    """``ids``: the objects the answer names, best first; ``count``: the number it states;
    ``places``: the remembered places it names."""

    ids: list[int] = field(default_factory=list)
    count: int | None = None
    places: list[str] = field(default_factory=list)


def answer_of(result: BaseModel) -> Answer | None:
    """The answer of a read tool's result; None for a result that answers no question about objects
    (a session or robot tool)."""
    if isinstance(result, ListObjectsResult):
        return Answer([o.id for o in result.objects], result.total)
    if isinstance(result, FindObjectsResult):
        return Answer([m.object.id for m in result.matches], len(result.matches))
    if isinstance(result, DescribeObjectResult):
        return Answer([result.ref.resolved_id])
    if isinstance(result, SpatialQueryResult):
        if result.relation == "distance" and result.target is not None and result.second is not None:
            return Answer([result.target.resolved_id, result.second.resolved_id])
        return Answer([h.object.id for h in result.results], len(result.results))
    if isinstance(result, QualityReportResult):
        return Answer([q.object.id for q in result.objects], result.total_below)
    if isinstance(result, RecallResult):
        ids = [m.object_id for m in result.memories if m.object_id is not None]
        places = [m.place for m in result.memories if m.place]
        return Answer(list(dict.fromkeys(ids)), len(result.memories), places)
    if isinstance(result, SceneSummaryResult):
        return Answer([], result.active_objects)
    return None
