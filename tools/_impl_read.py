"""The read tools: they change nothing."""

from __future__ import annotations

import math

from rapidfuzz import fuzz

from scene_model import AABB, SceneObject

from ._args import (
    AnswerVisualQuestionArgs,
    DescribeObjectArgs,
    FindObjectsArgs,
    ListObjectsArgs,
    MissionStatusArgs,
    QualityReportArgs,
    RecallArgs,
    SceneSummaryArgs,
    SpatialQueryArgs,
)
from ._convert import box_out, brief, detail, memory_item
from ._errors import ToolArgumentError, UnknownMemoryError, VLMNotConfiguredError
from ._inventory import nearest_fast, select_fast
from ._lexicon import stems_match
from ._registry import ToolKind, tool
from ._results import (
    DescribeObjectResult,
    FindMatch,
    FindObjectsResult,
    ListObjectsResult,
    MissionStatusResult,
    Neighbour,
    QualityItem,
    QualityReportResult,
    RecallResult,
    RegionQuality,
    SceneSummaryResult,
    SpatialQueryResult,
    VisualAnswer,
)
from ._scope import CallScope
from ._search import search_fast
from ._spatial import spatial_query_impl
from ._types import Reference
from ._vlm import VLMClient, normalize_image, png_data_url, render_plan


def planar(a: list[float] | tuple[float, ...], b: list[float] | tuple[float, ...]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def reference_point(scope: CallScope, ref: Reference, field: str = "reference") -> list[float]:
    floor = scope.view.scene.bounds.floor_z
    if isinstance(ref, list):
        return list(ref)
    pose = scope.ctx.viewpoint_pose(ref, scope.session_id)
    return [pose.x, pose.y, floor]


def _annotations(scope: CallScope) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for rec in scope.ctx._recall():
        if rec.object_id is not None:
            out.setdefault(rec.object_id, []).append(rec.text)
    return out


@tool(ToolKind.READ, ListObjectsArgs, ListObjectsResult)
def list_objects(scope: CallScope, a: ListObjectsArgs) -> ListObjectsResult:
    """List the objects in the map (the inventory), filtered by label, a named place (region) or a box,
    and by minimum/maximum rendering quality (PSNR dB) or surface coverage (0..1). Sort by id, label,
    quality (worst first), coverage (lowest first) or distance from a reference ('robot', 'operator'
    or an [x, y, z] point; horizontal distance). Paged with limit/offset; returns the total and the
    counts per label of the matching objects."""
    view = scope.view
    place = scope.ctx.place_point(a.region, field="region") if a.region is not None else None
    ref = reference_point(scope, a.reference) if a.reference is not None else None
    sel = select_fast(view.arrays, a, ref, place, scope.ctx.config.place_radius_m)
    page = sel.page(a.offset, a.limit)
    return ListObjectsResult(
        scene_version=view.version,
        total=sel.total,
        offset=a.offset,
        returned=len(page),
        counts_by_label=sel.counts,
        reference_point=ref,
        objects=[view.brief(o, d) for o, d in page],
    )


@tool(ToolKind.READ, FindObjectsArgs, FindObjectsResult)
def find_objects(scope: CallScope, a: FindObjectsArgs) -> FindObjectsResult:
    """Search the objects by free text: a label, a synonym ('couch' finds a sofa), a misspelling, a
    description, or words from an operator's annotation. Ranked best first; each match has a score
    in 0..1 and the reasons it matched (exact label, synonym, fuzzy, embedding similarity,
    candidate label, annotation)."""
    view = scope.view
    cfg = scope.ctx.config.search
    ranked = search_fast(
        a.query,
        view.search_index,
        _annotations(scope),
        use_embeddings=cfg.embeddings,
        min_embedding=cfg.min_embedding_score,
        min_fuzzy=cfg.min_fuzzy_score,
        limit=a.limit,
    )
    return FindObjectsResult(
        scene_version=view.version,
        query=a.query,
        matches=[FindMatch(object=view.brief(o), score=s, why=why) for o, s, why in ranked],
    )


@tool(ToolKind.READ, DescribeObjectArgs, DescribeObjectResult)
def describe_object(scope: CallScope, a: DescribeObjectArgs) -> DescribeObjectResult:
    """Everything known about one object: label and candidate labels with confidences, box, size,
    coverage, rendering quality, when it was seen, the operator's annotations on it, its three
    nearest neighbours and its distance from the robot. An id absorbed by a merge resolves to its
    survivor (via_merge=true)."""
    view = scope.view
    obj, ref = scope.ctx.resolve(view, a.object_id)
    others = nearest_fast(view.arrays, obj, 3)
    pose = scope.ctx.robot.pose()
    notes = [memory_item(r) for r in scope.ctx._recall(object_id=obj.id)]
    if ref.via_merge:
        notes += [memory_item(r) for r in scope.ctx._recall(object_id=a.object_id)]
    return DescribeObjectResult(
        ref=ref,
        object=detail(obj),
        annotations=notes,
        nearest=[Neighbour(id=o.id, label=o.label, distance_m=round(d, 4)) for d, o in others],
        distance_from_robot_m=None
        if pose is None
        else round(math.hypot(obj.centroid[0] - pose.x, obj.centroid[1] - pose.y), 4),
    )


@tool(ToolKind.READ, SpatialQueryArgs, SpatialQueryResult)
def spatial_query(scope: CallScope, a: SpatialQueryArgs) -> SpatialQueryResult:
    """Spatial relations computed from the objects' 3D boxes in the map frame: near (within radius_m
    of the target's box), on / under (footprint overlap, resting on the top / below it), left_of /
    right_of (as seen from the viewpoint, 'robot' or 'operator', looking at the target), between
    (two targets), nearest / farthest (to the target, or to the viewpoint without one; filter with
    label), and distance (box-to-box gap and centroid distance between two objects)."""
    return spatial_query_impl(scope, a)


@tool(ToolKind.READ, QualityReportArgs, QualityReportResult)
def quality_report(scope: CallScope, a: QualityReportArgs) -> QualityReportResult:
    """Objects and 2 m floor regions whose rendering quality (PSNR dB) is below max_psnr_db or whose
    surface coverage is below max_coverage, worst first: what to re-inspect."""
    view = scope.view
    items: list[QualityItem] = []
    for o in view.active:
        reasons: list[str] = []
        sev = 0.0
        p = o.quality.psnr_db
        if p is None:
            reasons.append("never rendered (no PSNR)")
            sev = max(sev, 1.0)
        elif p < a.max_psnr_db:
            reasons.append(f"PSNR {p:.1f} dB < {a.max_psnr_db:.1f} dB")
            sev = max(sev, min(1.0, (a.max_psnr_db - p) / max(a.max_psnr_db, 1e-6)))
        if o.coverage < a.max_coverage:
            reasons.append(f"coverage {o.coverage:.2f} < {a.max_coverage:.2f}")
            sev = max(sev, (a.max_coverage - o.coverage) / max(a.max_coverage, 1e-6))
        if reasons:
            items.append(QualityItem(object=brief(o), reasons=reasons, severity=round(sev, 4)))
    items.sort(key=lambda i: (-i.severity, i.object.id))
    b = view.scene.bounds.aabb
    cell = 2.0
    cells: dict[tuple[int, int], list[SceneObject]] = {}
    for o in view.active:
        key = (int((o.centroid[0] - b.min[0]) // cell), int((o.centroid[1] - b.min[1]) // cell))
        cells.setdefault(key, []).append(o)
    regions: list[tuple[float, RegionQuality]] = []
    for (i, j), objs in cells.items():
        ps = [o.quality.psnr_db for o in objs if o.quality.psnr_db is not None]
        mp = sum(ps) / len(ps) if ps else None
        mc = sum(o.coverage for o in objs) / len(objs)
        reasons = []
        if mp is None or mp < a.max_psnr_db:
            reasons.append(
                "no rendered views" if mp is None else f"mean PSNR {mp:.1f} dB < {a.max_psnr_db:.1f} dB"
            )
        if mc < a.max_coverage:
            reasons.append(f"mean coverage {mc:.2f} < {a.max_coverage:.2f}")
        if reasons:
            lo = (b.min[0] + i * cell, b.min[1] + j * cell, b.min[2])
            hi = (lo[0] + cell, lo[1] + cell, b.max[2])
            sev = max(
                0.0 if mp is None else (a.max_psnr_db - mp) / max(a.max_psnr_db, 1e-6), (a.max_coverage - mc)
            )
            regions.append(
                (
                    1.0 if mp is None else sev,
                    RegionQuality(
                        region=box_out(AABB(min=lo, max=hi)),
                        object_ids=sorted(o.id for o in objs),
                        mean_psnr_db=None if mp is None else round(mp, 3),
                        mean_coverage=round(mc, 4),
                        reasons=reasons,
                    ),
                )
            )
    regions.sort(key=lambda t: (-t[0], t[1].object_ids))
    return QualityReportResult(
        scene_version=view.version,
        max_psnr_db=a.max_psnr_db,
        max_coverage=a.max_coverage,
        total_below=len(items),
        objects=items[: a.limit],
        regions=[r for _, r in regions[: a.limit]],
    )


@tool(ToolKind.READ, SceneSummaryArgs, SceneSummaryResult)
def scene_summary(scope: CallScope, a: SceneSummaryArgs) -> SceneSummaryResult:
    """A summary of the current map: version, bounds, object counts per label, mean quality and
    coverage, the robot's pose and state, the operator's pose, the session's highlights, the named
    places and the pending proposals."""
    view = scope.view
    s = view.scene
    act = view.active
    ps = [o.quality.psnr_db for o in act if o.quality.psnr_db is not None]
    return SceneSummaryResult(
        scene_id=s.scene_id,
        scene_version=s.version,
        timestamp=s.timestamp,
        bounds=box_out(s.bounds.aabb),
        floor_z=s.bounds.floor_z,
        active_objects=len(act),
        absorbed_objects=sum(1 for o in s.objects if o.status.value == "absorbed"),
        removed_objects=sum(1 for o in s.objects if o.status.value == "removed"),
        labels=view.labels,
        mean_psnr_db=round(sum(ps) / len(ps), 3) if ps else None,
        mean_coverage=round(sum(o.coverage for o in act) / len(act), 4) if act else None,
        gaussian_count=s.gaussian_count,
        robot=scope.ctx.robot.state(),
        operator=scope.session.operator_pose,
        highlights=list(scope.session.highlights),
        places=sorted(r.name for r in scope.ctx.places().values() if r.name),
        pending_proposals=[p.proposal_id for p in scope.ctx.proposals.find(status="pending")],
    )


@tool(ToolKind.READ, RecallArgs, RecallResult)
def recall(scope: CallScope, a: RecallArgs) -> RecallResult:
    """Recall the operator's remembered annotations: by text, by object (an absorbed id also finds
    what was said about it before the merge) or by place name. With no argument, everything."""
    ctx = scope.ctx
    ref = None
    version: int | None = None
    if a.object_id is not None:
        view = scope.view
        version = view.version
        obj, ref = ctx.resolve(view, a.object_id)
        ids = {obj.id, a.object_id}
        recs = [r for r in ctx._recall() if r.object_id in ids]
    else:
        recs = list(ctx._recall())
    if a.place is not None:
        want = a.place.strip().lower()
        recs = [r for r in recs if r.name is not None and r.name.strip().lower() == want]
        if not recs:
            raise UnknownMemoryError(f"nothing remembered about a place named {a.place!r}", field="place")
    if a.query is not None:
        q = a.query.lower()
        recs = [r for r in recs if _note_matches(q, (r.text + " " + (r.name or "")).lower())]
    recs.sort(key=lambda r: r.id)
    return RecallResult(scene_version=version, ref=ref, memories=[memory_item(r) for r in recs])


def _note_matches(query: str, text: str) -> bool:
    """A note matches a recall query by its words' stems ("clean" finds "needs cleaning", "moved"
    finds "was moved") or by fuzzy token overlap (a misspelling)."""
    return stems_match(query, text) or fuzz.token_set_ratio(query, text) >= 70


@tool(ToolKind.READ, MissionStatusArgs, MissionStatusResult)
def mission_status(scope: CallScope, a: MissionStatusArgs) -> MissionStatusResult:
    """The robot's state (pose, moving, connected, speed limits) and its missions: one by id, else
    the running one, else all (newest last): accepted, running, arrived, failed, timed_out or
    cancelled, with the waypoint being driven to; a reinspect mission also reports its targets'
    quality before and after the new views were fused."""
    state, missions = scope.ctx.dispatcher.status(a.mission_id)
    reports = [r for r in (scope.ctx.reinspect.report(m.mission_id) for m in missions) if r is not None]
    return MissionStatusResult(robot=state, missions=missions, reinspect=reports)


@tool(ToolKind.READ, AnswerVisualQuestionArgs, VisualAnswer)
def answer_visual_question(scope: CallScope, a: AnswerVisualQuestionArgs) -> VisualAnswer:
    """Answer a visual question (colour, state, what is written on it) by sending the viewport
    image, or a rendered plan view of the map with the object marked, to the configured
    vision-language model endpoint. Errors clearly when no endpoint is configured."""
    cfg = scope.ctx.config.vlm
    if not cfg.url:
        raise VLMNotConfiguredError(
            "no vision-language model endpoint is configured; start the server with --vlm-url",
            field="vlm.url",
        )
    view = scope.view
    ref = None
    focus: SceneObject | None = None
    if a.object_id is not None:
        focus, ref = scope.ctx.resolve(view, a.object_id)
    if a.image is not None:
        try:
            image = normalize_image(a.image)
        except ValueError as exc:
            raise ToolArgumentError(str(exc), field="image") from exc
        source = "provided"
    else:
        b = view.scene.bounds.aabb
        boxes = [
            (o.id, o.label, (o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])) for o in view.active
        ]
        image = png_data_url(
            render_plan(boxes, (b.min[0], b.min[1], b.max[0], b.max[1]), focus.id if focus else None)
        )
        source = "rendered_plan"
    context = f"Scene version {view.version}."
    if focus is not None:
        context += (
            f" The question is about object {focus.id} ({focus.label}), centroid "
            f"({focus.centroid[0]:.2f}, {focus.centroid[1]:.2f}, {focus.centroid[2]:.2f}) m"
            + (", marked in red." if source == "rendered_plan" else ".")
        )
    client = VLMClient(cfg)
    try:
        answer = client.ask(a.question, image, context)
    finally:
        client.close()
    return VisualAnswer(
        answer=answer, model=cfg.model, ref=ref, image_source=source, scene_version=view.version
    )  # type: ignore[arg-type]


TOOLS = (
    list_objects,
    find_objects,
    describe_object,
    spatial_query,
    quality_report,
    scene_summary,
    recall,
    mission_status,
    answer_visual_question,
)
