"""The read tools against the hand-made room (real SQLite store)."""

from __future__ import annotations

import math

import pytest

from tools import (
    DescribeObjectResult,
    FindObjectsResult,
    ListObjectsResult,
    QualityReportResult,
    SceneSummaryResult,
    SpatialQueryResult,
    ToolContext,
    UnknownObjectIdError,
    UnresolvableObjectError,
    ViewpointUnavailableError,
    execute,
)
from tools._types import Pose2D


def run(ctx: ToolContext, name: str, **args: object) -> object:
    return execute(ctx, name, args)


def test_list_objects_filters_sorts_pages_and_counts(ctx: ToolContext) -> None:
    r = run(ctx, "list_objects")
    assert isinstance(r, ListObjectsResult)
    assert r.scene_version == 2
    assert [o.id for o in r.objects] == [1, 2, 3, 4, 5, 6, 7, 8]  # 9 absorbed, 10 removed
    assert r.counts_by_label["chair"] == 2
    r = run(ctx, "list_objects", label="CHAIR")
    assert [o.id for o in r.objects] == [3, 4]
    r = run(ctx, "list_objects", sort_by="distance", reference="robot", limit=2, offset=1)
    assert r.total == 8 and r.returned == 2 and r.offset == 1
    d = [o.distance_m for o in run(ctx, "list_objects", sort_by="distance", reference="robot").objects]
    assert d == sorted(d)  # type: ignore[type-var]
    nearest = run(ctx, "list_objects", sort_by="distance", reference=[7.0, 5.0, 0.0], limit=1).objects[0]
    assert nearest.id == 8 and nearest.distance_m == pytest.approx(0.5)
    r = run(ctx, "list_objects", max_quality_db=21.0)
    assert [o.id for o in r.objects] == [7, 8]
    r = run(ctx, "list_objects", min_coverage=0.85, sort_by="coverage")
    assert [o.id for o in r.objects] == [6, 1, 5]
    r = run(ctx, "list_objects", box={"min": [3.0, 2.0, 0.0], "max": [5.0, 4.0, 3.0]})
    assert [o.id for o in r.objects] == [1, 2, 7]


def test_list_objects_region_is_a_remembered_place(ctx: ToolContext) -> None:
    run(ctx, "remember", text="the dining area", point=[4.0, 3.0, 0.0], place="dining")
    r = run(ctx, "list_objects", region="Dining")
    assert {o.id for o in r.objects} == {1, 2, 3, 4, 7}  # within 2 m of (4, 3)


def test_describe_object_follows_merges_and_reports_it(ctx: ToolContext) -> None:
    r = run(ctx, "describe_object", object_id=9)
    assert isinstance(r, DescribeObjectResult)
    assert (r.ref.requested_id, r.ref.resolved_id, r.ref.via_merge, r.ref.scene_version) == (9, 3, True, 2)
    assert r.object.id == 3 and r.object.label == "chair"
    assert r.distance_from_robot_m == pytest.approx(math.hypot(2.0, 0.9), abs=1e-3)
    r = run(ctx, "describe_object", object_id=3)
    assert not r.ref.via_merge and r.ref.resolved_id == 3


def test_unknown_and_removed_ids_are_typed_errors(ctx: ToolContext) -> None:
    with pytest.raises(UnknownObjectIdError) as e:
        run(ctx, "describe_object", object_id=99)
    assert e.value.field == "object_id"
    with pytest.raises(UnresolvableObjectError) as e2:
        run(ctx, "describe_object", object_id=10)
    assert "no longer in the map" in e2.value.reason


def test_spatial_relations_from_boxes(ctx: ToolContext) -> None:
    def ids(**a: object) -> list[int]:
        r = run(ctx, "spatial_query", **a)
        assert isinstance(r, SpatialQueryResult)
        return [h.object.id for h in r.results]

    assert ids(relation="on", target_id=1) == [2]
    assert ids(relation="under", target_id=1) == [7]
    assert 1 in ids(relation="near", target_id=3, radius_m=0.5)
    assert ids(relation="left_of", target_id=1, label="chair") == [3]  # robot at (6, 1) looking at the table
    assert ids(relation="right_of", target_id=1, label="chair") == [4]
    assert ids(relation="nearest", target_id=6, label="chair", limit=1) == [3]
    assert ids(relation="farthest", label="chair", limit=1) == [4]
    between = ids(relation="between", target_id=5, second_id=6)
    assert 1 in between and 8 not in between
    r = run(ctx, "spatial_query", relation="distance", target_id=3, second_id=4)
    assert r.distance_m == pytest.approx(1.7) and r.centroid_distance_m == pytest.approx(2.2)


def test_left_right_flip_with_the_operator_viewpoint(ctx: ToolContext) -> None:
    with pytest.raises(ViewpointUnavailableError):
        run(ctx, "spatial_query", relation="left_of", target_id=1, viewpoint="operator")
    # The operator stands on the far side of the table (2, 5), so left and right swap.
    ctx.set_operator_pose("default", Pose2D(x=2.0, y=5.0, yaw=0.0))
    r = run(ctx, "spatial_query", relation="left_of", target_id=1, label="chair", viewpoint="operator")
    assert [h.object.id for h in r.results] == [4]
    assert r.frame.startswith("operator view")


def test_spatial_query_target_is_resolved_through_merges(ctx: ToolContext) -> None:
    r = run(ctx, "spatial_query", relation="near", target_id=9)
    assert r.target is not None and r.target.resolved_id == 3 and r.target.via_merge


def test_quality_report_worst_first(ctx: ToolContext) -> None:
    r = run(ctx, "quality_report", max_psnr_db=22.0, max_coverage=0.5)
    assert isinstance(r, QualityReportResult)
    assert [i.object.id for i in r.objects] == [8, 7]
    assert r.total_below == 2
    assert any(8 in reg.object_ids for reg in r.regions)


def test_scene_summary(ctx: ToolContext) -> None:
    r = run(ctx, "scene_summary")
    assert isinstance(r, SceneSummaryResult)
    assert (r.active_objects, r.absorbed_objects, r.removed_objects) == (8, 1, 1)
    assert r.labels["chair"] == 2
    assert r.robot.pose is not None and (r.robot.pose.x, r.robot.pose.y) == (6.0, 1.0)
    assert r.robot.max_speed_mps == 0.40 and r.robot.max_turn_rps == 0.45


def test_find_objects_synonyms_fuzzy_annotations(ctx: ToolContext) -> None:
    r = run(ctx, "find_objects", query="couch")
    assert isinstance(r, FindObjectsResult)
    assert r.matches[0].object.id == 5 and any("synonym" in w for w in r.matches[0].why)
    r = run(ctx, "find_objects", query="chiar")
    assert {m.object.id for m in r.matches[:2]} == {3, 4}
    assert any("fuzzy" in w for w in r.matches[0].why)
    r = run(ctx, "find_objects", query="the chairs")
    assert {m.object.id for m in r.matches[:2]} == {3, 4}
    run(ctx, "remember", text="wobbly leg, do not sit", object_id=4)
    r = run(ctx, "find_objects", query="wobbly")
    assert r.matches[0].object.id == 4 and any("annotation" in w for w in r.matches[0].why)
    assert run(ctx, "find_objects", query="zzqxv").matches == []  # type: ignore[attr-defined]


def test_results_name_their_objects_and_say_themselves(ctx: ToolContext) -> None:
    """``object_ids`` (most salient first) and ``summary`` on the typed results, no dict walking."""
    chairs = run(ctx, "list_objects", label="chair")
    assert isinstance(chairs, ListObjectsResult)
    assert chairs.named_ids() == [3, 4] and chairs.summary() == "2 found: chair 3, chair 4."
    none = run(ctx, "list_objects", label="piano")
    assert isinstance(none, ListObjectsResult)
    assert none.named_ids() == [] and none.summary() == "I found nothing matching."
    many = run(ctx, "list_objects", limit=6)
    assert isinstance(many, ListObjectsResult)
    assert many.summary().startswith("8 found: table 1, cup 2, chair 3, chair 4, sofa 5 and 1 more")
    d = run(ctx, "describe_object", object_id=9)  # absorbed into chair 3
    assert isinstance(d, DescribeObjectResult)
    assert d.named_ids()[0] == 3 and 9 not in d.named_ids()
    assert set(d.named_ids()[1:]) == {n.id for n in d.nearest}
    assert d.summary() == f"chair 3: at (4.0, 1.9), coverage {d.object.coverage:.0%}."
    dist = run(ctx, "spatial_query", relation="distance", target_id=1, second_id=5)
    assert isinstance(dist, SpatialQueryResult) and dist.distance_m is not None
    assert dist.named_ids()[:2] == [1, 5] and dist.summary() == f"They are {dist.distance_m:.2f} m apart."
    s = run(ctx, "scene_summary")
    assert isinstance(s, SceneSummaryResult) and s.named_ids() == []
    assert s.summary().startswith(f"Version {s.scene_version}: 8 objects, mean PSNR ")


def test_find_objects_falls_back_on_words_when_nothing_else_matches(ctx: ToolContext) -> None:
    """Without embeddings a description used to find nothing; the lexical fallback matches what a
    label is for ("sit" -> chairs, the sofa) and the words of a label, below any other evidence."""
    r = run(ctx, "find_objects", query="something to sit on")
    assert isinstance(r, FindObjectsResult)
    assert {m.object.id for m in r.matches} == {3, 4, 5}
    assert all(m.score <= 0.5 and any("lexical" in w for w in m.why) for m in r.matches)
    assert "what a chair is for: sit" in " ".join(r.matches[0].why)
    lit = run(ctx, "find_objects", query="where can I get some light", limit=1)
    assert [m.object.id for m in lit.matches] == [8]  # type: ignore[attr-defined]
    # a query that matches a label directly is ranked as before, with no lexical evidence
    sofa = run(ctx, "find_objects", query="sofa")
    assert not any("lexical" in w for m in sofa.matches for w in m.why)  # type: ignore[attr-defined]
    assert run(ctx, "find_objects", query="zzqxv").matches == []  # type: ignore[attr-defined]


def test_lexical_fallback_agrees_across_the_three_search_paths(ctx: ToolContext) -> None:
    from tools._search import SearchIndex, search, search_fast, search_reference

    objs = list(ctx.view().active)
    for q in ("something to sit on", "a place to store things", "what can I drink from", "the red one"):
        ref = search_reference(q, objs, {}, use_embeddings=False, min_embedding=0.45, min_fuzzy=80.0)
        got = search(q, objs, {}, use_embeddings=False, min_embedding=0.45, min_fuzzy=80.0)
        fast = search_fast(q, SearchIndex(objs), {}, use_embeddings=False, min_embedding=0.45, min_fuzzy=80.0)
        assert (
            [(o.id, s) for o, s, _ in got]
            == [(o.id, s) for o, s, _ in ref]
            == [(o.id, s) for o, s, _ in fast]
        )
        for limit in (0, 1, 2):
            lim = search_fast(
                q,
                SearchIndex(objs),
                {},
                use_embeddings=False,
                min_embedding=0.45,
                min_fuzzy=80.0,
                limit=limit,
            )
            assert [o.id for o, _, _ in lim] == [o.id for o, _, _ in ref][:limit]


def test_recall_matches_a_note_by_its_words_stems(ctx: ToolContext) -> None:
    """ "clean" finds "needs cleaning", "moved" finds "was moved here" (before: fuzzy token overlap only,
    which missed both); an unrelated word still finds nothing."""
    run(ctx, "remember", text="needs cleaning", object_id=5)
    run(ctx, "remember", text="the lamp was moved here yesterday", object_id=8)
    run(ctx, "remember", text="wobbly leg", object_id=4)
    ids = lambda q: [m.object_id for m in run(ctx, "recall", query=q).memories]  # type: ignore[attr-defined]  # noqa: E731
    assert ids("clean") == [5]
    assert ids("cleaned") == [5]
    assert ids("moves") == [8]
    assert ids("wobbly") == [4]  # the fuzzy path still works
    assert ids("broken window") == []
