"""Compaction keeps lineage; the layout is created, re-opened and migrated in place; memory persists."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from scene_model import (
    STORE_SCHEMA_VERSION,
    MemoryKind,
    MemoryRecordIn,
    ResolveStatus,
    SceneModel,
    SceneStore,
    SnapshotValidationError,
    StoreRuntimeError,
    UnknownVersionError,
    canonical_snapshot,
    evolve_snapshot,
    make_snapshot,
    open_store,
)
from scene_model._codec import header_json, object_json
from scene_model._tables import LAYOUT_V1_DDL, OPEN_END

RowCounts = Callable[[str], dict[str, int]]


def _history(n: int = 10) -> list[SceneModel]:
    snaps = [make_snapshot(1, 30)]
    for v in range(2, n + 1):
        merges = [(v, v + 10)] if v <= 6 else []
        snaps.append(evolve_snapshot(snaps[-1], changed=4, seed=v, merges=merges))
    return snaps


def test_compaction_keeps_lineage(store: SceneStore, store_url: str, row_counts: RowCounts) -> None:
    snaps = _history()
    for s in snaps:
        store.publish(s)
    before = row_counts(store_url)
    merges = list(store.merges_since(0))
    removed = store.compact(keep_last=3)
    after = row_counts(store_url)
    assert removed == (before["object_state"] - after["object_state"]) + 7
    assert after["object_state"] < before["object_state"]
    assert list(store.versions()) == [8, 9, 10]
    assert after["merge_event"] == before["merge_event"] and list(store.merges_since(0)) == merges
    assert after["object_identity"] == before["object_identity"]
    for s in snaps[7:]:
        assert store.at_version(s.version) == canonical_snapshot(s)
    with pytest.raises(UnknownVersionError):
        store.at_version(5)
    # a reference made at a compacted version still resolves causally through the kept lineage
    r = store.resolve(2, 1, "causal")
    assert (r.status, r.resolved_id, r.chain) == (ResolveStatus.RESOLVED, 12, (2, 12))
    with pytest.raises(UnknownVersionError) as ei:
        store.resolve(2, 1, "frozen")
    assert ei.value.field == "at_version"
    assert store.compact(keep_last=3) == 0
    nxt = evolve_snapshot(snaps[-1], changed=2)
    assert store.publish(nxt) == 11 and store.latest() == canonical_snapshot(nxt)
    with pytest.raises(SnapshotValidationError) as ej:
        store.compact(keep_last=0)
    assert ej.value.field == "keep_last"


def test_reopening_an_existing_file_keeps_everything(sqlite_url: str) -> None:
    snaps = _history(4)
    with open_store(sqlite_url) as s:
        for snap in snaps:
            s.publish(snap)
        rec = s.remember(
            MemoryRecordIn(kind=MemoryKind.OBJECT, text="the red mug", object_id=3, scene_version=4)
        )
    with open_store(sqlite_url) as s:
        assert list(s.versions()) == [1, 2, 3, 4]
        assert s.latest() == canonical_snapshot(snaps[-1])
        assert s.resolve(2, 1, "causal").resolved_id == 12
        assert s.recall(object_id=3) == [rec]
        assert s.publish(evolve_snapshot(snaps[-1], changed=1)) == 5


def _write_layout_v1(path: Path, snaps: list[SceneModel]) -> None:
    """A database as the layout-1 code wrote it: no object_identity, no state_hash."""
    eng = create_engine(f"sqlite:///{path}")
    with eng.begin() as conn:
        for ddl in LAYOUT_V1_DDL:
            conn.execute(text(ddl))
        open_rows: dict[int, tuple[int, str]] = {}
        for s in snaps:
            for o in s.objects:
                js = object_json(o)
                old = open_rows.get(o.id)
                if old is not None and old[1] == js:
                    continue
                if old is not None:
                    conn.execute(
                        text("UPDATE object_state SET valid_to = :v WHERE id = :i"),
                        {"v": s.version, "i": old[0]},
                    )
                rid = conn.execute(
                    text(
                        "INSERT INTO object_state (scene_id, object_id, valid_from, valid_to, state_json) "
                        "VALUES ('default', :o, :v, :t, :j) RETURNING id"
                    ),
                    {"o": o.id, "v": s.version, "t": OPEN_END, "j": js},
                ).scalar_one()
                open_rows[o.id] = (rid, js)
            for m in s.merges:
                if m.version == s.version:
                    conn.execute(
                        text(
                            "INSERT INTO merge_event (scene_id, absorbed_id, survivor_id, version, evidence) "
                            "VALUES ('default', :a, :s, :v, :e)"
                        ),
                        {"a": m.absorbed_id, "s": m.survivor_id, "v": m.version, "e": m.evidence},
                    )
            conn.execute(
                text(
                    "INSERT INTO scene_version (scene_id, version, timestamp, header_json, n_objects, n_written, "
                    "created_at) VALUES ('default', :v, :t, :h, :n, 0, 0)"
                ),
                {"v": s.version, "t": s.timestamp, "h": header_json(s), "n": len(s.objects)},
            )
    eng.dispose()


def test_a_layout_1_database_is_migrated_in_place(tmp_path: Path, row_counts: RowCounts) -> None:
    path = tmp_path / "old.db"
    snaps = _history(4)
    _write_layout_v1(path, snaps)
    url = f"sqlite:///{path}"
    with open_store(url) as s:
        eng = create_engine(url)
        with eng.connect() as conn:
            v = conn.execute(
                text("SELECT value FROM schema_meta WHERE key = 'store_schema_version'")
            ).scalar()
        eng.dispose()
        assert v == str(STORE_SCHEMA_VERSION)
        for snap in snaps:
            assert s.at_version(snap.version) == canonical_snapshot(snap)
        assert s.resolve(2, 1, "causal").resolved_id == 12  # identities were backfilled
        before = row_counts(url)["object_state"]
        s.publish(evolve_snapshot(snaps[-1], changed=2))  # backfilled hashes: only 2 rows are new
        assert row_counts(url)["object_state"] == before + 2


def test_a_newer_layout_is_refused(sqlite_url: str) -> None:
    open_store(sqlite_url).close()
    eng = create_engine(sqlite_url)
    with eng.begin() as conn:
        conn.execute(text("UPDATE schema_meta SET value = '99' WHERE key = 'store_schema_version'"))
    eng.dispose()
    with pytest.raises(StoreRuntimeError, match="newer than this code"):
        open_store(sqlite_url)


def test_foreign_tables_without_schema_meta_are_refused(sqlite_url: str) -> None:
    eng = create_engine(sqlite_url)
    with eng.begin() as conn:
        conn.execute(text("CREATE TABLE object_state (x INTEGER)"))
    eng.dispose()
    with pytest.raises(StoreRuntimeError, match="no schema_meta"):
        open_store(sqlite_url)


def test_memory_remember_recall_forget(store: SceneStore) -> None:
    a = store.remember(
        MemoryRecordIn(kind=MemoryKind.OBJECT, text="Grandma's MUG", object_id=7, scene_version=3)
    )
    b = store.remember(
        MemoryRecordIn(
            session_id="s2",
            kind=MemoryKind.PLACE,
            text="dock",
            name="Charging Dock",
            point=(1.0, 2.0, 0.0),
            scene_version=4,
        )
    )
    c = store.remember(
        MemoryRecordIn(kind=MemoryKind.POINT, text="100% wet floor", point=(0.5, 0.5, 0.0), scene_version=4)
    )
    assert store.recall() == [a, b, c]
    assert store.recall(session_id="s2") == [b]
    assert store.recall(object_id=7) == [a]
    assert store.recall(text="mug") == [a]
    assert store.recall(text="charging") == [b]
    assert store.recall(text="0% w") == [c] and store.recall(text="%") == [c]
    assert store.forget(a.id) is True and store.forget(a.id) is False
    assert store.recall() == [b, c]
