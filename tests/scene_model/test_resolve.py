"""resolve(): frozen / latest / causal on hand-built lineage (both backends)."""

from __future__ import annotations

import pytest

from scene_model import (
    ResolveMode,
    ResolveStatus,
    SceneModel,
    SceneStore,
    SnapshotValidationError,
    UnknownVersionError,
    evolve_snapshot,
    make_snapshot,
)


def _publish_history(store: SceneStore) -> list[SceneModel]:
    """v1: ids 0..9; v2: 1 -> 2; v3: 2 -> 3, 4 splits into (4, 10); v4: 5 -> 6, 6 removed later at v5."""
    s1 = make_snapshot(1, 10)
    s2 = evolve_snapshot(s1, merges=[(1, 2)], changed=2)
    s3 = evolve_snapshot(s2, merges=[(2, 3)], splits=[(4, (4, 10))])
    s4 = evolve_snapshot(s3, merges=[(5, 6)])
    s5 = evolve_snapshot(s4, removed=[6])
    snaps = [s1, s2, s3, s4, s5]
    for s in snaps:
        store.publish(s)
    return snaps


def test_causal_follows_a_chain_of_merges(store: SceneStore) -> None:
    _publish_history(store)
    r = store.resolve(1, 1, ResolveMode.CAUSAL, against_version=3)
    assert (r.status, r.resolved_id, r.chain, r.via_merge) == (ResolveStatus.RESOLVED, 3, (1, 2, 3), True)
    assert r.object is not None and r.object.id == 3 and r.read_version == 3


def test_causal_never_uses_a_future_merge(store: SceneStore) -> None:
    _publish_history(store)
    r = store.resolve(1, 1, "causal", against_version=2)
    assert (r.status, r.resolved_id, r.chain) == (ResolveStatus.RESOLVED, 2, (1, 2))
    r = store.resolve(1, 1, "causal", against_version=1)
    assert (r.status, r.resolved_id, r.via_merge) == (ResolveStatus.RESOLVED, 1, False)


def test_latest_mode_dangles_on_an_absorbed_id(store: SceneStore) -> None:
    _publish_history(store)
    r = store.resolve(1, 1, "latest")
    assert r.status is ResolveStatus.DANGLING and r.resolved_id is None
    assert r.object is not None and r.object.status.value == "absorbed"
    assert store.resolve(3, 1, "latest").resolved_id == 3


def test_frozen_returns_the_object_as_it_was(store: SceneStore) -> None:
    snaps = _publish_history(store)
    r = store.resolve(1, 1, "frozen")
    assert r.status is ResolveStatus.RESOLVED and r.read_version == 1
    assert r.object == snaps[0].object(1)


def test_a_split_is_ambiguous_never_a_silent_pick(store: SceneStore) -> None:
    _publish_history(store)
    r = store.resolve(4, 2, "causal")
    assert r.status is ResolveStatus.AMBIGUOUS
    assert r.candidates == (4, 10) and r.resolved_id is None
    # a reference made after the split means the post-split id 4
    r = store.resolve(4, 3, "causal")
    assert (r.status, r.resolved_id) == (ResolveStatus.RESOLVED, 4)
    # before the split was published it is not followed
    assert store.resolve(4, 2, "causal", against_version=2).resolved_id == 4


def test_a_removed_survivor_dangles(store: SceneStore) -> None:
    _publish_history(store)
    r = store.resolve(5, 1, "causal")
    assert r.status is ResolveStatus.DANGLING and r.chain == (5, 6)
    assert store.resolve(5, 1, "causal", against_version=4).resolved_id == 6


def test_unknown_ids_and_versions(store: SceneStore) -> None:
    _publish_history(store)
    assert store.resolve(999, 1, "causal").status is ResolveStatus.UNKNOWN
    # id 10 first appears at version 3: a reference made at version 2 cannot mean it
    assert store.resolve(10, 2, "latest").status is ResolveStatus.UNKNOWN
    with pytest.raises(UnknownVersionError) as ei:
        store.resolve(1, 4, "causal", against_version=3)
    assert ei.value.field == "at_version"
    with pytest.raises(UnknownVersionError) as ei:
        store.resolve(1, 1, "causal", against_version=9)
    assert ei.value.field == "against_version"
    with pytest.raises(SnapshotValidationError) as ej:
        store.resolve(1, 1, "sideways")
    assert ej.value.field == "mode"
