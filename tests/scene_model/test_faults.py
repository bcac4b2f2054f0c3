"""Bad input is refused with a typed error naming the field, and the store is unchanged."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest

from scene_model import (
    LineageError,
    MergeEvent,
    ObjectStatus,
    SceneModel,
    SceneModelError,
    SceneStore,
    SnapshotValidationError,
    VersionConflictError,
    evolve_snapshot,
    make_snapshot,
)
from scene_model._faults import before_version_row

Seeded = tuple[SceneStore, str, SceneModel, Callable[[str], dict[str, int]]]


@pytest.fixture
def seeded(store: SceneStore, store_url: str, row_counts: Callable[[str], dict[str, int]]) -> Seeded:
    s1 = make_snapshot(1, 8)
    s2 = evolve_snapshot(s1, merges=[(0, 1)], changed=2)
    store.publish(s1)
    store.publish(s2)
    return store, store_url, s2, row_counts


def _refused(
    seeded: Seeded,
    bad: Any,
    err: type[SceneModelError],
    field: str,
    reason: str,
) -> None:
    store, url, _, row_counts = seeded
    before = (list(store.versions()), store.latest(), list(store.merges_since(0)), row_counts(url))
    with pytest.raises(err) as ei:
        store.publish(bad)
    assert ei.value.field == field, ei.value
    assert reason in ei.value.reason, ei.value.reason
    after = (list(store.versions()), store.latest(), list(store.merges_since(0)), row_counts(url))
    assert after == before


def _next(s2: SceneModel, **kw: Any) -> SceneModel:
    return evolve_snapshot(s2, changed=3, **kw)


def _as_dict(s: SceneModel) -> dict[str, Any]:
    d: dict[str, Any] = json.loads(s.model_dump_json())
    return d


def test_schema_invalid_snapshot(seeded: Seeded) -> None:
    d = _as_dict(_next(seeded[2]))
    d["objects"][3]["label_confidence"] = 1.5
    _refused(seeded, d, SnapshotValidationError, "objects[3].label_confidence", "less than or equal to 1")


def test_schema_invalid_json_text(seeded: Seeded) -> None:
    d = _as_dict(_next(seeded[2]))
    d["objects"][0]["aabb"] = {"min": [0, 0, 0], "max": [-1, 0, 0]}
    _refused(seeded, json.dumps(d), SnapshotValidationError, "objects[0].aabb", "must be <= max")


def test_wrong_schema_version(seeded: Seeded) -> None:
    d = _as_dict(_next(seeded[2]))
    d["schema_version"] = "0.9"
    _refused(seeded, d, SnapshotValidationError, "schema_version", "1.1")


@pytest.mark.parametrize("version", [1, 2])
def test_non_monotonic_version(seeded: Seeded, version: int) -> None:
    bad = _next(seeded[2], version=version).model_copy(update={"merges": ()})
    _refused(seeded, bad, VersionConflictError, "version", "not greater than the latest stored version 2")


def test_merge_into_unknown_id(seeded: Seeded) -> None:
    s3 = _next(seeded[2])
    bad = s3.model_copy(
        update={"merges": (*s3.merges, MergeEvent(absorbed_id=2, survivor_id=999, version=3, evidence=0.9))}
    )
    _refused(seeded, bad, LineageError, "merges[1].survivor_id", "merge into unknown id 999")


def test_merge_cycle_in_one_version(seeded: Seeded) -> None:
    bad = _next(seeded[2], merges=[(2, 3), (3, 2)])
    _refused(seeded, bad, LineageError, "merges[1]", "merge cycle: 2 -> 3 -> 2")


def test_merge_cycle_across_versions(seeded: Seeded) -> None:
    # 0 -> 1 is stored (v2); 1 -> 0 would close the loop
    bad = _next(seeded[2], merges=[(1, 0)])
    _refused(seeded, bad, LineageError, "merges[1]", "merge cycle: 1 -> 0 -> 1")


def test_absorbed_id_cannot_come_back(seeded: Seeded) -> None:
    s3 = _next(seeded[2])
    objs = tuple(o.model_copy(update={"status": ObjectStatus.ACTIVE}) if o.id == 0 else o for o in s3.objects)
    _refused(seeded, s3.model_copy(update={"objects": objs}), LineageError, "objects[0].status", "absorbed")


def test_rewritten_history(seeded: Seeded) -> None:
    s3 = _next(seeded[2])
    bad = s3.model_copy(
        update={"merges": (MergeEvent(absorbed_id=0, survivor_id=5, version=2, evidence=0.9),)}
    )
    _refused(seeded, bad, LineageError, "merges[0]", "not in the stored history")


def test_duplicate_id_in_json(seeded: Seeded) -> None:
    d = _as_dict(_next(seeded[2]))
    d["objects"].append(dict(d["objects"][4]))
    _refused(
        seeded, d, SnapshotValidationError, f"objects[{len(d['objects']) - 1}].id", "duplicate object id 4"
    )


def test_duplicate_id_in_an_unvalidated_model(seeded: Seeded) -> None:
    s3 = _next(seeded[2])
    bad = s3.model_copy(update={"objects": (*s3.objects, s3.objects[5])})
    _refused(seeded, bad, SnapshotValidationError, f"objects[{len(s3.objects)}].id", "duplicate object id 5")


def test_split_into_missing_result(seeded: Seeded) -> None:
    s3 = _next(seeded[2], splits=[(4, (4, 50))])
    bad = s3.model_copy(update={"objects": tuple(o for o in s3.objects if o.id != 50)})
    _refused(seeded, bad, LineageError, "splits[0].result_ids", "split result 50")


def test_a_failure_inside_the_transaction_rolls_back(seeded: Seeded) -> None:
    store, url, s2, row_counts = seeded
    before = (list(store.versions()), row_counts(url))

    def boom() -> None:
        raise KeyboardInterrupt  # not an Exception: still must roll back

    with pytest.raises(KeyboardInterrupt), before_version_row(boom):
        store.publish(_next(s2, merges=[(2, 3)], added=2))
    assert (list(store.versions()), row_counts(url)) == before
    assert store.publish(_next(s2, merges=[(2, 3)], added=2)) == 3
