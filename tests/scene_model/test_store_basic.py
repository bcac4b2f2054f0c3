"""Publish / read round trips on both backends."""

from __future__ import annotations

from pathlib import Path

import pytest

from scene_model import (
    SceneStore,
    SceneStoreAPI,
    UnknownObjectError,
    UnknownVersionError,
    canonical_snapshot,
    evolve_snapshot,
    make_snapshot,
    open_store,
)


def test_is_a_scene_store_api(store: SceneStore) -> None:
    assert isinstance(store, SceneStoreAPI)


def test_empty_store(store: SceneStore) -> None:
    assert store.latest_version() is None
    assert list(store.versions()) == []
    with pytest.raises(UnknownVersionError):
        store.latest()


def test_round_trip_every_version(store: SceneStore) -> None:
    snaps = [make_snapshot(1, 30, seed=3)]
    for _ in range(5):
        snaps.append(evolve_snapshot(snaps[-1], changed=4, seed=1, added=1))
    for s in snaps:
        assert store.publish(s) == s.version
    assert store.latest_version() == 6
    assert list(store.versions()) == [1, 2, 3, 4, 5, 6]
    assert store.latest() == canonical_snapshot(snaps[-1])
    for s in snaps:
        assert store.at_version(s.version) == canonical_snapshot(s)
    fresh = open_store(store.url)  # no cache from the publishes: everything from the database
    try:
        assert fresh.latest() == canonical_snapshot(snaps[-1])
        for s in snaps:
            assert fresh.at_version(s.version) == canonical_snapshot(s)
    finally:
        fresh.close()


def test_unchanged_objects_are_not_rewritten(store: SceneStore) -> None:
    s1 = make_snapshot(1, 50, seed=1)
    store.publish(s1)
    s2 = evolve_snapshot(s1, changed=3, seed=2)
    store.publish(s2)
    changed = {o.id for o in s2.objects} - {o.id for o in s2.objects if o in set(s1.objects)}
    assert len(changed) == 3
    for o in s2.objects:
        hist = store.object_history(o.id)
        if o.id in changed:
            assert [(f, t) for f, t, _ in hist] == [(1, 2), (2, None)]
            assert hist[1][2] == o
        else:
            assert [(f, t) for f, t, _ in hist] == [(1, None)]


def test_disappearing_object_leaves_the_version(store: SceneStore) -> None:
    s1 = make_snapshot(1, 5)
    store.publish(s1)
    s2 = s1.model_copy(update={"version": 2, "objects": s1.objects[1:]})
    store.publish(s2)
    with pytest.raises(UnknownObjectError) as ei:
        store.get_object(s1.objects[0].id)
    assert ei.value.field == "object_id"
    assert store.get_object(s1.objects[0].id, version=1) == s1.objects[0]
    assert store.at_version(1) == canonical_snapshot(s1)


def test_merges_and_splits_since(store: SceneStore) -> None:
    s1 = make_snapshot(1, 10)
    s2 = evolve_snapshot(s1, merges=[(1, 2)])
    s3 = evolve_snapshot(s2, splits=[(3, (3, 10))], merges=[(4, 5)])
    for s in (s1, s2, s3):
        store.publish(s)
    assert [(m.absorbed_id, m.survivor_id, m.version) for m in store.merges_since(0)] == [
        (1, 2, 2),
        (4, 5, 3),
    ]
    assert [m.absorbed_id for m in store.merges_since(2)] == [4]
    assert [(s.source_id, s.result_ids) for s in store.splits_since(1)] == [(3, (3, 10))]
    assert store.at_version(2).merges == s2.merges
    assert store.latest().splits == s3.splits


def test_latest_is_cached_until_a_new_version(sqlite_store: SceneStore) -> None:
    s1 = make_snapshot(1, 20)
    sqlite_store.publish(s1)
    a = sqlite_store.latest()
    assert sqlite_store.latest() is a
    sqlite_store.publish(evolve_snapshot(s1, changed=2))
    b = sqlite_store.latest()
    assert b is not a and b.version == 2


def test_a_second_process_sees_new_versions(store_url: str) -> None:
    from scene_model import open_store

    w, r = open_store(store_url), open_store(store_url)
    try:
        s1 = make_snapshot(1, 10)
        w.publish(s1)
        assert r.latest().version == 1
        s2 = evolve_snapshot(s1, changed=5, merges=[(0, 1)])
        w.publish(s2)
        assert r.latest() == canonical_snapshot(s2)
        assert r.resolve(0, 1, "causal").resolved_id == 1
    finally:
        w.close()
        r.close()


def test_unreachable_databases_are_store_errors(tmp_path: Path) -> None:
    from scene_model import StoreUnavailableError, open_store

    with pytest.raises(StoreUnavailableError):
        open_store("postgresql+psycopg://postgres@127.0.0.1:1/test")
    with pytest.raises(StoreUnavailableError):
        open_store(f"sqlite:///{tmp_path / 'no' / 'such' / 'dir.db'}")
    with pytest.raises(StoreUnavailableError) as ei:
        open_store("mysql://x/y")
    assert ei.value.field == "url"


def test_a_reader_following_the_writer_matches_full_reads(store_url: str) -> None:
    """latest() in a reading process patches its cached snapshot with the rows changed since;
    the full materialization (a fresh store, no cache) is the reference."""
    from scene_model import open_store

    w, r = open_store(store_url), open_store(store_url)
    try:
        s = make_snapshot(1, 25, seed=9)
        w.publish(s)
        assert r.latest() == canonical_snapshot(s)
        steps = [
            {"changed": 5, "merges": [(0, 1)]},
            {"changed": 0},
            {"changed": 3, "splits": [(2, (2, 40, 41))], "removed": [3], "added": 2},
            {"drop": [5, 6]},  # objects that vanish from the snapshot altogether
            {"changed": 7, "merges": [(4, 7)]},
            {"compact": True, "changed": 2},  # the reader's cached version gets compacted away
            {"changed": 4, "added": 1},
            {"readd": 5},  # an id below the largest comes back: the patched order must be re-sorted
        ]
        dropped = {o.id: o for o in s.objects if o.id in (5, 6)}
        for step in steps:
            if "readd" in step:
                s = s.model_copy(update={"version": s.version + 1, "objects": (*s.objects, dropped[5])})
            elif "drop" in step:
                s = s.model_copy(
                    update={
                        "version": s.version + 1,
                        "objects": tuple(o for o in s.objects if o.id not in step["drop"]),
                    }
                )
            else:
                kw = {k: v for k, v in step.items() if k != "compact"}
                s = evolve_snapshot(s, seed=s.version, **kw)  # type: ignore[arg-type]
            w.publish(s)
            if step.get("compact"):
                w.compact(keep_last=1)
            got = r.latest()
            assert got == canonical_snapshot(s)
            assert w.latest() == got  # the writer's own cache, seeded by publish
            fresh = open_store(store_url)
            try:
                assert fresh.at_version(s.version) == got
            finally:
                fresh.close()
    finally:
        w.close()
        r.close()
