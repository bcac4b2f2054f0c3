"""``SceneStore``: the versioned Scene Model store over SQLAlchemy 2 (SQLite file or PostgreSQL).

Writing: ``publish`` runs in one transaction under the writer lock (SQLite ``BEGIN IMMEDIATE``;
PostgreSQL ``pg_advisory_xact_lock`` with ``lock_timeout``). It closes the rows of objects that
changed or disappeared (``valid_to = v``), inserts rows only for new or changed objects (their
canonical JSON hash differs from the open row's), appends lineage, and inserts the
``scene_version`` row last (``_publish.py``). Readers only read versions that have a committed
``scene_version`` row, and a version's rows are selected by ``valid_from <= v < valid_to``, which a
later publish never changes for ``v`` - so no reader sees half a version.

Reading: ``latest()`` costs one indexed query (the newest version) when the materialized latest
snapshot is cached in this process; object rows are immutable, so decoded rows are cached by
row id and reading another version only decodes rows not seen before.

Operator memory (``_memory_store.py``), artefacts (``_artifacts.py``) and retention
(``_retention.py``) are statements of their own, run here inside this class's transactions.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, select, text

from ._api import SceneStoreAPI
from ._artifacts import Artifact, ArtifactInfo, check_artifact, read_artifact, write_artifact
from ._codec import assemble_snapshot, decode_object, parse_snapshot
from ._db import make_engines, mapped_db_errors, store_backend
from ._errors import (
    SnapshotValidationError,
    UnknownObjectError,
    UnknownVersionError,
    VersionConflictError,
)
from ._lineage import LineageIndex, validate_new_lineage
from ._lineage_rows import load_lineage
from ._memory import MemoryRecord, MemoryRecordIn
from ._memory_store import delete_memory, insert_memory, select_memories
from ._migrate import ensure_schema, stored_schema_version
from ._models import MergeEvent, SceneModel, SceneObject, SplitEvent
from ._publish import OpenState, VersionPlan, objects_by_id, plan_version, write_version
from ._resolution import resolve_reference
from ._resolve import Resolution, ResolveMode
from ._retention import check_keep_last, compact_scene, postgres_bytes, sqlite_bytes
from ._tables import OPEN_END, STORE_SCHEMA_VERSION, ObjectStateRow, VersionRow, table_of
from ._watch import announce, announce_artifact

DEFAULT_URL = "sqlite:///cogreal.db"
_ROW_CACHE_MAX = 200_000

OS = table_of(ObjectStateRow).c
V = table_of(VersionRow).c


# hot read statements, built once (statement construction dominates a cached read otherwise)
_Q_LATEST = text("SELECT max(version) FROM scene_version WHERE scene_id = :s")
_Q_HAS_VERSION = text("SELECT version FROM scene_version WHERE scene_id = :s AND version = :v")
_Q_ENDED_BETWEEN = text(
    "SELECT object_id FROM object_state WHERE scene_id = :s AND valid_to > :b AND valid_to <= :v"
)
_Q_STARTED_BETWEEN = text(
    "SELECT id, state_json FROM object_state "
    "WHERE scene_id = :s AND valid_from > :b AND valid_from <= :v AND valid_to > :v"
)
_Q_OBJECT_AT = text(
    "SELECT id, state_json FROM object_state "
    "WHERE scene_id = :s AND object_id = :o AND valid_from <= :v AND valid_to > :v"
)


@dataclass
class _SceneCache:
    """The materialized latest snapshot of a scene in this process."""

    version: int
    snapshot: SceneModel
    by_id: dict[int, SceneObject] | None = None


@dataclass
class _LineageCache:
    index: LineageIndex
    upto: int  # every event/identity with version <= upto is loaded


class SceneStore:
    """The SQL implementation of ``SceneStoreAPI`` (see ``_api.py`` for the contract)."""

    def __init__(self, url: str, *, writer_timeout_s: float = 5.0, echo: bool = False) -> None:
        self.url = url
        self._writer_timeout_s = writer_timeout_s
        self.backend, _ = store_backend(url)
        self._lock = threading.Lock()
        self._scene_cache: dict[str, _SceneCache] = {}
        self._lineage: dict[str, _LineageCache] = {}
        self._open: dict[str, OpenState] = {}
        self._rows: dict[int, SceneObject] = {}
        with mapped_db_errors("open"):
            self._reader, self._writer, self._fast = make_engines(url, self.backend, writer_timeout_s, echo)
            with self._read_tx() as conn:
                current = stored_schema_version(conn) == STORE_SCHEMA_VERSION
            if not current:  # create or migrate under the writer lock (re-checked there)
                with self._write_tx() as conn:
                    ensure_schema(conn, self.backend)

    # -- transactions -------------------------------------------------------------------------
    @contextlib.contextmanager
    def _write_tx(self, scene_id: str = "") -> Iterator[Connection]:
        with self._writer.begin() as conn:
            if self.backend == "postgresql":
                ms = max(1, int(self._writer_timeout_s * 1000))
                conn.exec_driver_sql(f"SET LOCAL lock_timeout = '{ms}ms'")
                conn.execute(
                    text("SELECT pg_advisory_xact_lock(hashtext(current_schema() || ':cogreal:' || :s))"),
                    {"s": scene_id},
                )
            yield conn

    @contextlib.contextmanager
    def _read_tx(self) -> Iterator[Connection]:
        with self._reader.begin() as conn:
            yield conn

    @contextlib.contextmanager
    def _fast_conn(self) -> Iterator[Connection]:
        """A connection for single independent statements (no transaction)."""
        with self._fast.connect() as conn:
            yield conn

    def clear_caches(self) -> None:
        """Drop every in-process cache (materialized latest snapshots, decoded rows, lineage)."""
        with self._lock:
            self._scene_cache.clear()
            self._lineage.clear()
            self._open.clear()
            self._rows.clear()

    def close(self) -> None:
        self._reader.dispose()
        self._writer.dispose()
        self._fast.dispose()

    def __enter__(self) -> SceneStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- publish --------------------------------------------------------------------------------
    def publish(self, snapshot: SceneModel | Mapping[str, Any] | str | bytes) -> int:
        """Store ``snapshot`` as one new version (see ``SceneStoreAPI.publish``)."""
        snap = parse_snapshot(snapshot)
        by_id = objects_by_id(snap)
        sid, v = snap.scene_id, snap.version
        with mapped_db_errors("publish"), self._write_tx(sid) as conn:
            latest = self._latest_version(conn, sid)
            if latest is not None and v <= latest:
                raise VersionConflictError(
                    f"version {v} is not greater than the latest stored version {latest}", field="version"
                )
            lin = self._lineage_index(conn, sid, latest or 0)
            merges, splits = validate_new_lineage(snap, lin.index, latest or 0, by_id)
            prev = self._open_state(conn, sid, latest)
            plan = plan_version(snap, by_id, prev, lin.index.first_version.keys(), merges, splits)
            write_version(conn, snap, plan)
        self._published(snap, by_id, plan, lin.index)
        announce(self.url, sid, v)  # readers in this process wake now (scene_model._watch)
        return v

    def _published(
        self, snap: SceneModel, by_id: dict[int, SceneObject], plan: VersionPlan, before: LineageIndex
    ) -> None:
        """Advance this process's caches past a committed publish."""
        sid, v, objs = snap.scene_id, snap.version, snap.objects
        with self._lock:
            self._open[sid] = OpenState(v, plan.hashes, objs)
            idx = before.copy()
            for m in plan.merges:
                idx.add_merge(m)
            for s in plan.splits:
                idx.add_split(s)
            for oid in plan.new_ids:
                idx.add_identity(oid, v)
            self._lineage[sid] = _LineageCache(idx, v)
            ids = list(by_id)  # input order; int sorts run in C
            # readers in this process (e.g. the tools server beside the mapper) get the new
            # version without a decode: the same form a database read returns
            self._scene_cache[sid] = _SceneCache(
                v,
                snap.model_copy(
                    update={
                        "objects": objs if ids == sorted(ids) else tuple(by_id[k] for k in sorted(ids)),
                        "merges": idx.merges_upto(v),
                        "splits": idx.splits_upto(v),
                    }
                ),
            )

    def _open_state(self, conn: Connection, sid: str, latest: int | None) -> OpenState:
        """Hashes of the open rows (cached from this process's last publish when still current)."""
        if latest is None:
            return OpenState(0, {}, ())
        cached = self._open.get(sid)
        if cached is not None and cached.version == latest:
            return cached
        res = conn.execute(
            select(OS.object_id, OS.state_hash).where(OS.scene_id == sid, OS.valid_to == OPEN_END)
        )
        return OpenState(latest, {int(oid): str(h) for oid, h in res}, ())

    # -- lineage cache --------------------------------------------------------------------------
    def _lineage_index(self, conn: Connection, sid: str, upto: int) -> _LineageCache:
        """The lineage index with every event of versions ``<= upto`` (loaded incrementally)."""
        with self._lock:
            cached = self._lineage.get(sid)
        if cached is not None and cached.upto == upto:
            return cached
        if cached is None or cached.upto > upto:
            cached = _LineageCache(LineageIndex(), 0)
        idx = cached.index.copy()
        load_lineage(conn, sid, idx, cached.upto, upto)
        fresh = _LineageCache(idx, upto)
        with self._lock:
            cur = self._lineage.get(sid)
            if cur is None or cur.upto <= upto:
                self._lineage[sid] = fresh
        return fresh

    # -- reading --------------------------------------------------------------------------------
    @staticmethod
    def _latest_version(conn: Connection, sid: str) -> int | None:
        v = conn.execute(_Q_LATEST, {"s": sid}).scalar()
        return None if v is None else int(v)

    def latest_version(self, scene_id: str = "default") -> int | None:
        with mapped_db_errors("latest_version"), self._read_tx() as conn:
            return self._latest_version(conn, scene_id)

    def latest(self, scene_id: str = "default") -> SceneModel:
        with self._lock:
            cached = self._scene_cache.get(scene_id)
        with mapped_db_errors("latest"):
            if cached is not None:
                with self._fast_conn() as conn:
                    v = self._latest_version(conn, scene_id)
                if v == cached.version:
                    return cached.snapshot
            with self._read_tx() as conn:
                v = self._latest_version(conn, scene_id)
                if v is None:
                    raise UnknownVersionError(f"scene {scene_id!r} has no published version", field="version")
                if cached is not None and cached.version == v:
                    return cached.snapshot
                snap, by_id = self._materialize(conn, scene_id, v, cached)
        with self._lock:
            cur = self._scene_cache.get(scene_id)
            if cur is None or cur.version <= v:
                self._scene_cache[scene_id] = _SceneCache(v, snap, by_id)
        return snap

    def at_version(self, version: int, scene_id: str = "default") -> SceneModel:
        with self._lock:
            cached = self._scene_cache.get(scene_id)
        with mapped_db_errors("at_version"), self._read_tx() as conn:
            if cached is not None and cached.version == version:
                return cached.snapshot
            return self._materialize(conn, scene_id, version)[0]

    def _decode_rows(self, res: Iterable[Any]) -> Iterator[SceneObject]:
        """Decode ``(row id, state_json, ...)`` rows, through the row cache (rows are immutable)."""
        rows = self._rows
        for r in res:
            obj = rows.get(r[0])
            if obj is None:
                obj = decode_object(r[1])
                if len(rows) >= _ROW_CACHE_MAX:
                    rows.clear()
                rows[r[0]] = obj
            yield obj

    def _materialize(
        self, conn: Connection, sid: str, v: int, base: _SceneCache | None = None
    ) -> tuple[SceneModel, dict[int, SceneObject] | None]:
        """The snapshot at ``v`` (and its objects by id, in id order, when built incrementally).

        From ``base`` (an older cached snapshot that is still retained) plus the rows that started
        or ended since it when given, else from every row valid at ``v``.
        """
        hdr = conn.execute(select(V.header_json).where(V.scene_id == sid, V.version == v)).scalar()
        if hdr is None:
            raise UnknownVersionError(
                f"version {v} of scene {sid!r} does not exist (not published or compacted)", field="version"
            )
        by_id: dict[int, SceneObject] | None = None
        if (
            base is not None
            and base.version < v
            and conn.execute(_Q_HAS_VERSION, {"s": sid, "v": base.version}).first()
        ):
            # rows with valid_to > base.version survive compaction while base.version is retained
            b = base.version
            started = {
                o.id: o
                for o in self._decode_rows(conn.execute(_Q_STARTED_BETWEEN, {"s": sid, "b": b, "v": v}))
            }
            ended = {int(r[0]) for r in conn.execute(_Q_ENDED_BETWEEN, {"s": sid, "b": b, "v": v})}
            old = base.by_id if base.by_id is not None else {o.id: o for o in base.snapshot.objects}
            by_id = dict(old)  # keeps id order; a changed object keeps its place
            for oid in ended - started.keys():
                by_id.pop(oid, None)
            last = next(reversed(old), -1) if old else -1
            in_order = True
            for oid, obj in started.items():
                if oid not in by_id and oid < last:
                    in_order = False
                by_id[oid] = obj
            if not in_order:
                by_id = {k: by_id[k] for k in sorted(by_id)}
            objs = tuple(by_id.values())
        else:
            res = conn.execute(
                select(OS.id, OS.state_json)
                .where(OS.scene_id == sid, OS.valid_from <= v, OS.valid_to > v)
                .order_by(OS.object_id)
            )
            objs = tuple(self._decode_rows(res))
        lin = self._lineage_index(conn, sid, self._latest_version(conn, sid) or v)
        snap = assemble_snapshot(str(hdr), objs, lin.index.merges_upto(v), lin.index.splits_upto(v))
        return snap, by_id

    def scenes(self) -> dict[str, int]:
        """Every scene that has a published version, with its newest version."""
        with mapped_db_errors("scenes"), self._read_tx() as conn:
            res = conn.execute(text("SELECT scene_id, max(version) FROM scene_version GROUP BY scene_id"))
            return {str(r[0]): int(r[1]) for r in sorted(res, key=lambda r: str(r[0]))}

    def versions(self, scene_id: str = "default") -> Sequence[int]:
        with mapped_db_errors("versions"), self._read_tx() as conn:
            res = conn.execute(select(V.version).where(V.scene_id == scene_id).order_by(V.version))
            return [int(r[0]) for r in res]

    def _object_at(self, conn: Connection, sid: str, object_id: int, v: int) -> SceneObject | None:
        with self._lock:
            cached = self._scene_cache.get(sid)
        if cached is not None and cached.version == v:
            if cached.by_id is None:
                cached.by_id = {o.id: o for o in cached.snapshot.objects}
            return cached.by_id.get(object_id)
        row = conn.execute(_Q_OBJECT_AT, {"s": sid, "o": object_id, "v": v}).first()
        if row is None:
            return None
        obj = self._rows.get(row[0])
        return obj if obj is not None else decode_object(row[1])

    def _require_version(self, conn: Connection, sid: str, v: int, field: str) -> None:
        ok = conn.execute(_Q_HAS_VERSION, {"s": sid, "v": v}).first()
        if ok is None:
            raise UnknownVersionError(
                f"version {v} of scene {sid!r} does not exist (not published or compacted)", field=field
            )

    def get_object(
        self, object_id: int, version: int | None = None, scene_id: str = "default"
    ) -> SceneObject:
        with mapped_db_errors("get_object"), self._read_tx() as conn:
            v = self._latest_version(conn, scene_id) if version is None else version
            if v is None:
                raise UnknownVersionError(f"scene {scene_id!r} has no published version", field="version")
            if version is not None:
                self._require_version(conn, scene_id, v, "version")
            obj = self._object_at(conn, scene_id, object_id, v)
            if obj is None:
                raise UnknownObjectError(
                    f"object {object_id} is not in version {v} of scene {scene_id!r}", field="object_id"
                )
            return obj

    def object_history(
        self, object_id: int, scene_id: str = "default"
    ) -> Sequence[tuple[int, int | None, SceneObject]]:
        with mapped_db_errors("object_history"), self._read_tx() as conn:
            latest = self._latest_version(conn, scene_id) or 0
            res = conn.execute(
                select(OS.valid_from, OS.valid_to, OS.state_json)
                .where(OS.scene_id == scene_id, OS.object_id == object_id, OS.valid_from <= latest)
                .order_by(OS.valid_from)
            )
            out = [(int(f), None if int(t) == OPEN_END else int(t), decode_object(js)) for f, t, js in res]
        if not out:
            raise UnknownObjectError(f"object {object_id} has no stored state", field="object_id")
        return out

    def merges_since(self, version: int, scene_id: str = "default") -> Sequence[MergeEvent]:
        with mapped_db_errors("merges_since"), self._read_tx() as conn:
            latest = self._latest_version(conn, scene_id) or 0
            idx = self._lineage_index(conn, scene_id, latest).index
        return [m for m in idx.merges if m.version > version]

    def splits_since(self, version: int, scene_id: str = "default") -> Sequence[SplitEvent]:
        with mapped_db_errors("splits_since"), self._read_tx() as conn:
            latest = self._latest_version(conn, scene_id) or 0
            idx = self._lineage_index(conn, scene_id, latest).index
        return [s for s in idx.splits if s.version > version]

    # -- resolve --------------------------------------------------------------------------------
    def resolve(
        self,
        object_id: int,
        at_version: int,
        mode: ResolveMode | str,
        against_version: int | None = None,
        scene_id: str = "default",
    ) -> Resolution:
        try:
            mode = ResolveMode(mode)
        except ValueError as exc:
            raise SnapshotValidationError(
                f"unknown mode {mode!r}; use one of {[m.value for m in ResolveMode]}", field="mode"
            ) from exc
        with mapped_db_errors("resolve"):
            with self._lock:
                cached = self._scene_cache.get(scene_id)
                lin = self._lineage.get(scene_id)
            if cached is not None and lin is not None and lin.upto == cached.version:
                # everything is in memory if the latest version is still the cached one
                with self._fast_conn() as conn:
                    latest = self._latest_version(conn, scene_id)
                    if (
                        latest == cached.version
                        and against_version in (None, latest)
                        and (mode is not ResolveMode.FROZEN or at_version == latest)
                    ):
                        return self._resolve_in(
                            conn, latest, object_id, at_version, mode, against_version, scene_id
                        )
            with self._read_tx() as conn:
                latest = self._latest_version(conn, scene_id)
                return self._resolve_in(conn, latest, object_id, at_version, mode, against_version, scene_id)

    def _resolve_in(
        self,
        conn: Connection,
        latest: int | None,
        object_id: int,
        at_version: int,
        mode: ResolveMode,
        against_version: int | None,
        scene_id: str,
    ) -> Resolution:
        if latest is None:
            raise UnknownVersionError(f"scene {scene_id!r} has no published version", field="version")
        a = latest if against_version is None else against_version
        if against_version is not None and a != latest:
            if a > latest:
                raise UnknownVersionError(
                    f"version {a} is newer than the latest version {latest}", field="against_version"
                )
            self._require_version(conn, scene_id, a, "against_version")
        if at_version < 1 or at_version > a:
            raise UnknownVersionError(
                f"reference version {at_version} must be in [1, {a}] (the version resolved against)",
                field="at_version",
            )

        def check_frozen() -> None:
            if at_version != latest:
                self._require_version(conn, scene_id, at_version, "at_version")

        return resolve_reference(
            self._lineage_index(conn, scene_id, latest).index,
            object_id,
            at_version,
            mode,
            a,
            lambda oid, v: self._object_at(conn, scene_id, oid, v),
            check_frozen,
        )

    # -- memory ---------------------------------------------------------------------------------
    def remember(self, record: MemoryRecordIn) -> MemoryRecord:
        with mapped_db_errors("remember"), self._writer.begin() as conn:
            return insert_memory(conn, record, time.time())

    def recall(
        self, session_id: str | None = None, object_id: int | None = None, text: str | None = None
    ) -> Sequence[MemoryRecord]:
        with mapped_db_errors("recall"), self._read_tx() as conn:
            return select_memories(conn, session_id, object_id, text)

    def forget(self, memory_id: int) -> bool:
        with mapped_db_errors("forget"), self._writer.begin() as conn:
            return delete_memory(conn, memory_id)

    # -- artefacts (mesh, Gaussians) ----------------------------------------------------------------
    def put_artifact(
        self,
        version: int,
        kind: str,
        data: bytes,
        content_type: str = "application/octet-stream",
        scene_id: str = "default",
        *,
        keep: int = 2,
    ) -> ArtifactInfo:
        check_artifact(kind, data, content_type)
        with mapped_db_errors("put_artifact"), self._write_tx(scene_id) as conn:
            self._require_version(conn, scene_id, version, "version")
            info = write_artifact(conn, scene_id, version, kind, data, content_type, keep)
        announce_artifact(self.url, scene_id, kind, version)  # after the commit (scene_model._watch)
        return info

    def get_artifact(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> Artifact | None:
        with mapped_db_errors("get_artifact"), self._read_tx() as conn:
            out = read_artifact(conn, scene_id, kind, version, with_data=True)
        assert out is None or isinstance(out, Artifact)
        return out

    def artifact_info(
        self, kind: str, version: int | None = None, scene_id: str = "default"
    ) -> ArtifactInfo | None:
        with mapped_db_errors("artifact_info"), self._read_tx() as conn:
            return read_artifact(conn, scene_id, kind, version, with_data=False)

    # -- retention ------------------------------------------------------------------------------
    def compact(self, keep_last: int, scene_id: str = "default") -> int:
        check_keep_last(keep_last)
        with mapped_db_errors("compact"), self._write_tx(scene_id) as conn:
            return compact_scene(conn, scene_id, keep_last)

    # -- introspection (bench, CLI) -------------------------------------------------------------
    def storage_bytes(self) -> int:
        """Bytes the database occupies (SQLite: file pages after a WAL checkpoint; PG: table sizes)."""
        with mapped_db_errors("storage_bytes"):
            if self.backend == "sqlite":
                return sqlite_bytes(self._writer)
            with self._reader.connect() as conn:
                return postgres_bytes(conn)


def open_store(url: str = DEFAULT_URL, *, writer_timeout_s: float = 5.0) -> SceneStore:
    """Open (creating or migrating the layout) the store at ``url``.

    ``sqlite:///path.db`` (the embedded default; WAL, busy timeout, foreign keys) or
    ``postgresql+psycopg://user@host:port/db`` (add ``?options=-csearch_path%3DSCHEMA`` to use a
    schema). ``writer_timeout_s`` is how long a publish waits for another writer before
    ``WriterConflictError``.
    """
    return SceneStore(url, writer_timeout_s=writer_timeout_s)


def _conforms(store: SceneStore) -> SceneStoreAPI:
    """Static check (mypy): ``SceneStore`` implements the ``SceneStoreAPI`` protocol."""
    return store
