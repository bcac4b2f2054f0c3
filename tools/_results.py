"""Result models of every tool. ``scene_version`` is always the version that was read."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Literal

from pydantic import Field

from ._types import BoxOut, ObjectBrief, Pose2D, ResolvedRef, ResultModel

ProposalStatus = Literal["pending", "accepted", "declined", "expired", "superseded"]
MissionState = Literal["accepted", "running", "arrived", "failed", "timed_out", "cancelled"]


def _ids(*groups: Iterable[int]) -> list[int]:
    """The ids of ``groups`` in order, each once."""
    return list(dict.fromkeys(i for g in groups for i in g))


def _names(objs: Sequence[ObjectBrief], limit: int = 5) -> str:
    more = f" and {len(objs) - limit} more" if len(objs) > limit else ""
    return ", ".join(o.name() for o in objs[:limit]) + more


def _found(objs: Sequence[ObjectBrief], total: int) -> str:
    return f"{total} found: {_names(objs)}." if objs else "I found nothing matching."


# -- pieces ---------------------------------------------------------------------------------
class LabelScore(ResultModel):
    label: str
    confidence: float


class ObjectDetail(ResultModel):
    id: int
    label: str
    label_confidence: float
    candidate_labels: list[LabelScore]
    status: str
    centroid: list[float]
    aabb: BoxOut
    size: list[float]
    yaw: float | None = Field(description="box yaw about +z when an oriented box is known")
    coverage: float
    psnr_db: float | None
    views: int
    first_seen: float
    last_seen: float


class MemoryItem(ResultModel):
    id: int
    kind: Literal["object", "point", "place"]
    text: str
    object_id: int | None
    point: list[float] | None
    place: str | None
    scene_version: int
    created_at: float

    def named_ids(self) -> list[int]:
        return [] if self.object_id is None else [self.object_id]


class RobotState(ResultModel):
    pose: Pose2D | None
    connected: bool
    moving: bool
    mission_id: str | None
    max_speed_mps: float
    max_turn_rps: float


class PathPoint(ResultModel):
    """A planned via point on the floor (map frame, metres)."""

    x: float
    y: float


class Waypoint(ResultModel):
    pose: Pose2D
    target: ResolvedRef | None = None
    standoff_m: float | None = None
    note: str = ""
    path: list[PathPoint] = Field(
        default_factory=list,
        description="the planned collision-free via points from the previous waypoint (or the robot) to "
        "this pose, both ends excluded; the robot drives through them in order",
    )
    path_length_m: float | None = Field(default=None, description="length of the planned leg, metres")

    def named_ids(self) -> list[int]:
        return [] if self.target is None else self.target.named_ids()


class Proposal(ResultModel):
    """A robot action waiting for the operator's confirmation. Nothing moves until it is accepted."""

    proposal_id: str
    session_id: str
    tool: str
    arguments: dict[str, object]
    mission: Literal["navigate", "approach", "inspect", "reinspect", "patrol"]
    targets: list[ResolvedRef]
    waypoints: list[Waypoint] = Field(description="the exact goal poses, in order")
    scene_version: int
    created_at: float
    expires_at: float
    status: ProposalStatus
    mission_id: str | None = Field(default=None, description="set once the accepted proposal is released")
    message: str = ""

    def named_ids(self) -> list[int]:
        return _ids(*(t.named_ids() for t in self.targets), *(w.named_ids() for w in self.waypoints))


class MissionInfo(ResultModel):
    mission_id: str
    proposal_id: str
    mission: str
    status: MissionState
    waypoint_index: int
    waypoints: list[Waypoint]
    started_at: float
    updated_at: float
    message: str = ""
    cause: str | None = Field(
        default=None,
        description="why it ended, when not arrived: the robot's (aborted, rejected, timeout, "
        "connection_lost) or ours (cancelled, no_path, refused, map_changed)",
    )

    def named_ids(self) -> list[int]:
        return _ids(*(w.named_ids() for w in self.waypoints))


# -- read -----------------------------------------------------------------------------------
class ListObjectsResult(ResultModel):
    scene_version: int
    total: int = Field(description="objects matching the filters (before paging)")
    offset: int
    returned: int
    counts_by_label: dict[str, int] = Field(description="label -> count among the matching objects")
    reference_point: list[float] | None
    objects: list[ObjectBrief]

    def named_ids(self) -> list[int]:
        return [o.id for o in self.objects]

    def summary(self) -> str:
        return _found(self.objects, self.total)


class FindMatch(ResultModel):
    object: ObjectBrief
    score: float = Field(description="0..1, higher is better")
    why: list[str] = Field(description="what matched: exact label, synonym, fuzzy, embedding, annotation")


class FindObjectsResult(ResultModel):
    scene_version: int
    query: str
    matches: list[FindMatch]

    def named_ids(self) -> list[int]:
        return [m.object.id for m in self.matches]

    def summary(self) -> str:
        return _found([m.object for m in self.matches], len(self.matches))


class Neighbour(ResultModel):
    id: int
    label: str
    distance_m: float


class DescribeObjectResult(ResultModel):
    ref: ResolvedRef
    object: ObjectDetail
    annotations: list[MemoryItem]
    nearest: list[Neighbour]
    distance_from_robot_m: float | None

    def named_ids(self) -> list[int]:
        notes = [a.named_ids() for a in self.annotations]
        return _ids(self.ref.named_ids(), [self.object.id], *notes, [n.id for n in self.nearest])

    def summary(self) -> str:
        o = self.object
        at = f"({o.centroid[0]:.1f}, {o.centroid[1]:.1f})" if len(o.centroid) >= 2 else "?"
        return f"{o.label} {o.id}: at {at}, coverage {o.coverage:.0%}."


class SpatialHit(ResultModel):
    object: ObjectBrief
    value_m: float | None = Field(description="the distance (or lateral offset) the ranking used")
    why: str


class SpatialQueryResult(ResultModel):
    scene_version: int
    relation: str
    frame: str = Field(description="the frame the relation was evaluated in")
    viewpoint: Pose2D | None
    target: ResolvedRef | None
    second: ResolvedRef | None
    distance_m: float | None = Field(description="for 'distance': box-to-box gap between the two objects")
    centroid_distance_m: float | None
    results: list[SpatialHit]

    def named_ids(self) -> list[int]:
        refs = [r.named_ids() for r in (self.target, self.second) if r is not None]
        return _ids(*refs, [h.object.id for h in self.results])

    def summary(self) -> str:
        if self.distance_m is not None:
            return f"They are {self.distance_m:.2f} m apart."
        return _found([h.object for h in self.results], len(self.results))


class QualityItem(ResultModel):
    object: ObjectBrief
    reasons: list[str]
    severity: float = Field(description="0..1, worst first")


class RegionQuality(ResultModel):
    region: BoxOut
    object_ids: list[int]
    mean_psnr_db: float | None
    mean_coverage: float
    reasons: list[str]


class QualityReportResult(ResultModel):
    scene_version: int
    max_psnr_db: float
    max_coverage: float
    total_below: int
    objects: list[QualityItem]
    regions: list[RegionQuality]

    def named_ids(self) -> list[int]:
        return [q.object.id for q in self.objects]

    def summary(self) -> str:
        if not self.objects:
            return "Every object is above the quality thresholds."
        worst = _names([q.object for q in self.objects])
        return f"{self.total_below} below the thresholds, worst first: {worst}."


class SceneSummaryResult(ResultModel):
    scene_id: str
    scene_version: int
    timestamp: float
    bounds: BoxOut
    floor_z: float
    active_objects: int
    absorbed_objects: int
    removed_objects: int
    labels: dict[str, int]
    mean_psnr_db: float | None
    mean_coverage: float | None
    gaussian_count: int
    robot: RobotState
    operator: Pose2D | None
    highlights: list[int]
    places: list[str]
    pending_proposals: list[str]

    def summary(self) -> str:
        return (
            f"Version {self.scene_version}: {self.active_objects} objects, "
            f"mean PSNR {self.mean_psnr_db or 0:.1f} dB."
        )


class RecallResult(ResultModel):
    scene_version: int | None
    ref: ResolvedRef | None
    memories: list[MemoryItem]

    def named_ids(self) -> list[int]:
        ref = [] if self.ref is None else self.ref.named_ids()
        return _ids(ref, *(m.named_ids() for m in self.memories))

    def summary(self) -> str:
        if not self.memories:
            return "I have nothing noted about that."
        return "; ".join(m.text for m in self.memories[:3])


class ReinspectTarget(ResultModel):
    """One object of a reinspect mission: its quality (the Scene Model's ``quality`` and ``coverage``)
    when the mission started and in the map that holds the frames taken at its viewpoints.

    ``psnr_before_db`` / ``psnr_after_db`` are the published pooled numbers (each over the object's
    window of views at that time: different views before and after). ``rule`` says what ``gain_db`` /
    ``rose`` compare: ``same_views`` (the object's per-view scores were published): PSNR pooled over
    the same views before and after, the ``same_views`` of the window at the start still scored after
    (as rendered then, and by the after map) and the ``new_views`` taken since (before: the mission's
    baseline rendering of each, the map the mapper froze when the mission started, ``new_views_baseline``;
    without one the map's prediction made before it fused the view, ``new_views_predicted``; either by a
    map holding at least every frame the start map held; after: the after map's rendering); ``window``: no
    per-view scores, the pooled numbers."""

    object_id: int
    psnr_before_db: float | None
    coverage_before: float
    views_before: int
    version_before: int
    psnr_after_db: float | None = None
    coverage_after: float | None = None
    views_after: int | None = None
    version_after: int | None = None
    rule: Literal["same_views", "window"] | None = Field(
        default=None, description="what gain_db / rose compare (None: not measured yet)"
    )
    psnr_same_views_before_db: float | None = Field(
        default=None, description="PSNR over the same views as the map at the start rendered / predicted them"
    )
    psnr_same_views_after_db: float | None = Field(
        default=None, description="PSNR over the same views as the after map rendered them"
    )
    same_views: int | None = Field(
        default=None, description="views of the start's window still scored after (same pixels)"
    )
    new_views: int | None = Field(
        default=None, description="views taken since the start, scored by their prediction before"
    )
    new_views_unpredicted: int | None = Field(
        default=None,
        description="views taken since the start left out: no prediction, or one by a map older than the start's",
    )
    new_views_baseline: int | None = Field(
        default=None,
        description="of the new views, those scored before by the mission's baseline (the map the mapper "
        "froze when it saw the mission start, holding at least every frame the start map held)",
    )
    new_views_predicted: int | None = Field(
        default=None,
        description="of the new views, those scored before by the map's prediction (no usable baseline)",
    )
    gain_db: float | None = Field(
        default=None, description="after - before under ``rule`` (None if either is None)"
    )
    rose: bool | None = Field(
        default=None,
        description="PSNR rose under ``rule`` (None when either side is unmeasured: see ``first_measured``)",
    )
    first_measured: bool = Field(
        default=False,
        description="the object had no PSNR when the mission started and has one after (no gain to compare)",
    )
    window_gain_db: float | None = Field(
        default=None, description="psnr_after - psnr_before, the pooled windows (None if either is)"
    )
    window_rose: bool | None = Field(default=None, description="the pooled window's PSNR rose")


class ReinspectReport(ResultModel):
    """Before / after of a reinspect mission. ``outcome``: ``awaiting_views`` (the robot is on its
    way or the mapper has not yet fused its frames), ``measured`` (every target re-measured in the map
    that holds the mission's frames), ``not_remeasured`` (``cause``: ``map_behind``, the map had not
    fused frames up to the mission's end within the wait; ``not_reobserved``, it had, and they did not
    show a target again; ``map_unchanged``, no new view of a target within the wait: our stack's, the
    mapper's), ``mission_failed`` (the mission ended other than arrived; ``cause`` says whose)."""

    mission_id: str
    outcome: Literal["awaiting_views", "measured", "not_remeasured", "mission_failed"]
    cause: str | None = None
    arrived_at: float | None = None
    after_rule: Literal["fused_to_mission_end", "first_new_view"] | None = Field(
        default=None,
        description="how 'after' was chosen: the first version whose map has fused frames up to the "
        "mission's end (its robot pose stamped at or after the arrival), or, for a map not stamped on "
        "the tools' clock, the first version after arrival with a newer view of the target",
    )
    fused_until: float | None = Field(
        default=None, description="the capture time of the newest frame fused in the 'after' version"
    )
    targets: list[ReinspectTarget]

    def named_ids(self) -> list[int]:
        return [t.object_id for t in self.targets]


class MissionStatusResult(ResultModel):
    robot: RobotState
    missions: list[MissionInfo]
    reinspect: list[ReinspectReport] = Field(
        default_factory=list, description="before / after quality of the listed reinspect missions"
    )

    def named_ids(self) -> list[int]:
        return _ids(*(m.named_ids() for m in self.missions))

    def summary(self) -> str:
        state = self.missions[-1].status if self.missions else "none"
        return f"Robot {'moving' if self.robot.moving else 'idle'}; last mission: {state}."


class VisualAnswer(ResultModel):
    answer: str
    model: str
    ref: ResolvedRef | None
    image_source: Literal["provided", "rendered_plan"]
    scene_version: int

    def named_ids(self) -> list[int]:
        return [] if self.ref is None else self.ref.named_ids()

    def summary(self) -> str:
        return self.answer


# -- session --------------------------------------------------------------------------------
class HighlightResult(ResultModel):
    scene_version: int
    highlighted: list[int]
    refs: list[ResolvedRef]

    def named_ids(self) -> list[int]:
        return _ids(*(r.named_ids() for r in self.refs))

    def summary(self) -> str:
        return f"Highlighted {self.highlighted}."


class ViewpointResult(ResultModel):
    scene_version: int
    look_at: list[float]
    ref: ResolvedRef | None

    def named_ids(self) -> list[int]:
        return [] if self.ref is None else self.ref.named_ids()

    def summary(self) -> str:
        return "View moved."


class RememberResult(ResultModel):
    memory: MemoryItem
    ref: ResolvedRef | None

    def named_ids(self) -> list[int]:
        return _ids(self.memory.named_ids(), [] if self.ref is None else self.ref.named_ids())

    def summary(self) -> str:
        return "Noted."


class ForgetResult(ResultModel):
    forgotten: list[int]

    def summary(self) -> str:
        return "Forgotten."


# -- robot ----------------------------------------------------------------------------------
class ProposalResult(ResultModel):
    requires_confirmation: Literal[True] = True
    proposal: Proposal
    superseded: list[str] = Field(default_factory=list, description="older pending proposals this replaced")

    def named_ids(self) -> list[int]:
        return self.proposal.named_ids()

    def summary(self) -> str:
        return f"Proposal {self.proposal.proposal_id} waits for the operator's confirmation."


class CancelResult(ResultModel):
    cancelled: list[str]
    declined_proposals: list[str]
    robot: RobotState

    def summary(self) -> str:
        return "Stopped."
