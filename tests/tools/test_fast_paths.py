"""Every fast path against its readable reference, on a seeded 400-object scene."""

from __future__ import annotations

import itertools

import pytest

from scene_model import make_snapshot
from tools import ListObjectsArgs, SceneView
from tools._inventory import nearest_fast, nearest_reference, select_fast, select_reference
from tools._search import search, search_fast, search_reference


@pytest.fixture(scope="module")
def view() -> SceneView:
    return SceneView(make_snapshot(1, 400, seed=3))


CASES = [
    {},
    {"label": "Chair"},
    {"sort_by": "distance", "reference": [2.0, 3.0, 0.0]},
    {"sort_by": "quality", "max_coverage": 0.6},
    {"sort_by": "coverage", "min_quality_db": 20.0, "max_quality_db": 30.0},
    {"sort_by": "label", "box": {"min": [1.0, 1.0, 0.0], "max": [6.0, 5.0, 2.0]}},
    {"label": "box", "sort_by": "distance", "reference": [9.0, 1.0, 0.0], "min_coverage": 0.3},
    {"labels": ["Chair", "table", "no such class"], "sort_by": "label"},
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("place", [None, [5.0, 4.0, 0.0]])
def test_select_fast_matches_reference(
    view: SceneView, case: dict[str, object], place: list[float] | None
) -> None:
    a = ListObjectsArgs.model_validate(case)
    ref = a.reference if isinstance(a.reference, list) else None
    fast = select_fast(view.arrays, a, ref, place, 2.0)
    slow = select_reference(view.active, a, ref, place, 2.0)
    assert fast.ids() == slow.ids()
    assert fast.counts == slow.counts
    assert fast.total == slow.total > 0
    if slow.distances is not None:
        assert fast.distances == pytest.approx(slow.distances, abs=1e-12)
    assert [o.id for o, _ in fast.page(3, 7)] == slow.ids()[3:10]


def test_nearest_fast_matches_reference(view: SceneView) -> None:
    zero_ties = 0
    for target, k in itertools.product(itertools.islice(view.active, 0, 400, 37), (1, 3, 5, 40, 500)):
        fast = nearest_fast(view.arrays, target, k)
        slow = nearest_reference(view.active, target, k)
        assert [o.id for _, o in fast] == [o.id for _, o in slow]
        assert [d for d, _ in fast] == pytest.approx([d for d, _ in slow], abs=1e-12)
        zero_ties += sum(1 for d, _ in slow if d == 0.0) > 1
    assert zero_ties > 0  # touching boxes: equal gaps, ordered by id


@pytest.mark.parametrize(
    "query", ["chair", "couch", "chiar", "the monitors", "trash can", "keybaord", "xyz", "a box"]
)
def test_search_fast_matches_reference(view: SceneView, query: str) -> None:
    notes = {view.active[0].id: ["a chair with a wobbly leg"], view.active[5].id: ["keyboard tray"]}
    kw: dict[str, object] = {"use_embeddings": False, "min_embedding": 0.45, "min_fuzzy": 80.0}
    fast = search(query, view.active, notes, groups=view.search_groups, **kw)  # type: ignore[arg-type]
    slow = search_reference(query, view.active, notes, **kw)  # type: ignore[arg-type]
    assert [(o.id, s, sorted(w)) for o, s, w in fast] == [(o.id, s, sorted(w)) for o, s, w in slow]


SEARCH_QUERIES = ["chair", "couch", "chiar", "the monitors", "trash can", "keybaord", "xyz", "a box", "plant"]


@pytest.mark.parametrize("query", SEARCH_QUERIES)
@pytest.mark.parametrize("limit", [None, 1, 5, 40])
def test_search_index_matches_reference(view: SceneView, query: str, limit: int | None) -> None:
    notes = {
        view.active[0].id: ["a chair with a wobbly leg"],
        view.active[5].id: ["keyboard tray"],
        view.active[9].id: ["the box by the plant"],
        10**6: ["not in the scene"],
    }
    kw: dict[str, object] = {"use_embeddings": False, "min_embedding": 0.45, "min_fuzzy": 80.0}
    fast = search_fast(query, view.search_index, notes, limit=limit, **kw)  # type: ignore[arg-type]
    slow = search_reference(query, view.active, notes, **kw)  # type: ignore[arg-type]
    want = slow if limit is None else slow[:limit]
    assert [(o.id, s, w) for o, s, w in fast] == [(o.id, s, w) for o, s, w in want]
    grouped = search(query, view.active, notes, groups=view.search_groups, limit=limit, **kw)  # type: ignore[arg-type]
    assert [(o.id, s, w) for o, s, w in grouped] == [(o.id, s, w) for o, s, w in want]


def test_search_index_ties_at_the_limit() -> None:
    """Many equal scores: the cut at ``limit`` keeps the lowest ids, as the reference does."""
    snap = make_snapshot(1, 300, seed=11)
    v = SceneView(snap)
    kw: dict[str, object] = {"use_embeddings": False, "min_embedding": 0.45, "min_fuzzy": 80.0}
    for query in ("chair", "table", "box"):
        slow = search_reference(query, v.active, {}, **kw)  # type: ignore[arg-type]
        for limit in (1, 2, 3, 7, len(slow), len(slow) + 3):
            fast = search_fast(query, v.search_index, {}, limit=limit, **kw)  # type: ignore[arg-type]
            assert [(o.id, s) for o, s, _ in fast] == [(o.id, s) for o, s, _ in slow[:limit]]
