"""Merge/split lineage: validation of new events and resolution of references through them.

Pure Python over an in-memory ``LineageIndex`` so that the store (which keeps one index per scene,
refreshed incrementally) and the tests use the same rules:

* an id is absorbed at most once, into an id that is present and active in the snapshot that
  publishes the merge; an absorbed id never comes back as active;
* a split's results are present and active; its source is known and not absorbed;
* events newer than the latest stored version are new (normally they carry the snapshot's
  version; a snapshot published after a gap may carry events of the skipped versions); events at
  or before the latest stored version must equal what is stored.

Causal resolution of a reference to ``c`` made at version ``r`` against version ``a`` follows
events with ``version <= a`` only. Events at or before ``r`` are followed only when they had
already ended ``c`` at ``r`` (a merge of ``c``, or a split that did not keep ``c``); later events
on ``c`` are followed in version order, each successor continuing from the event's version.
One terminal id is a resolution; several (a split) are an ambiguity, never a silent pick.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from ._errors import LineageError
from ._models import MergeEvent, ObjectStatus, SceneModel, SceneObject, SplitEvent

MAX_STEPS = 100_000

Event = MergeEvent | SplitEvent


@dataclass
class LineageIndex:
    """Every merge/split of one scene and the first version each id appeared in."""

    merges: list[MergeEvent] = field(default_factory=list)
    splits: list[SplitEvent] = field(default_factory=list)
    merge_of: dict[int, MergeEvent] = field(default_factory=dict)  # absorbed id -> event
    splits_of: dict[int, list[SplitEvent]] = field(default_factory=dict)  # source id -> events
    first_version: dict[int, int] = field(default_factory=dict)  # object id -> first version seen

    def add_merge(self, m: MergeEvent) -> None:
        self.merges.append(m)
        self.merge_of[m.absorbed_id] = m

    def add_split(self, s: SplitEvent) -> None:
        self.splits.append(s)
        self.splits_of.setdefault(s.source_id, []).append(s)

    def add_identity(self, object_id: int, version: int) -> None:
        self.first_version.setdefault(object_id, version)

    def copy(self) -> LineageIndex:
        return LineageIndex(
            merges=list(self.merges),
            splits=list(self.splits),
            merge_of=dict(self.merge_of),
            splits_of={k: list(v) for k, v in self.splits_of.items()},
            first_version=dict(self.first_version),
        )

    def merges_upto(self, version: int) -> tuple[MergeEvent, ...]:
        return tuple(m for m in self.merges if m.version <= version)

    def splits_upto(self, version: int) -> tuple[SplitEvent, ...]:
        return tuple(s for s in self.splits if s.version <= version)


class _Known:
    """Membership in "stored ids or ids of this snapshot" without building the union."""

    def __init__(self, stored: Mapping[int, int], current: Mapping[int, SceneObject]) -> None:
        self._stored, self._current = stored, current

    def __contains__(self, oid: object) -> bool:
        return oid in self._stored or oid in self._current


def validate_new_lineage(
    snapshot: SceneModel,
    index: LineageIndex,
    latest: int = 0,
    by_id: Mapping[int, SceneObject] | None = None,
) -> tuple[list[MergeEvent], list[SplitEvent]]:
    """Check ``snapshot``'s lineage against the stored ``index`` (complete up to the stored
    version ``latest``); return the new events. ``by_id`` is ``snapshot``'s objects by id (built
    when not given).

    Raises ``LineageError`` naming the offending field. ``index`` is not modified.
    """
    in_snapshot = {o.id: o for o in snapshot.objects} if by_id is None else by_id
    known = _Known(index.first_version, in_snapshot)

    for oid, old in index.merge_of.items():  # few merges, many objects: walk the merges
        obj = in_snapshot.get(oid)
        if obj is not None and obj.status is ObjectStatus.ACTIVE:
            i = next(k for k, o in enumerate(snapshot.objects) if o.id == oid)
            raise LineageError(
                f"id {obj.id} was absorbed into {old.survivor_id} at version {old.version}; "
                "an absorbed id cannot become active again",
                field=f"objects[{i}].status",
            )

    new_merges: list[MergeEvent] = []
    merge_of = dict(index.merge_of)
    for i, m in enumerate(snapshot.merges):
        f = f"merges[{i}]"
        if m.version <= latest:
            if index.merge_of.get(m.absorbed_id) != m:
                raise LineageError(
                    f"event at version {m.version} is not in the stored history (events at or "
                    f"before the latest stored version {latest} must equal what is stored)",
                    field=f,
                )
            continue
        prior = merge_of.get(m.absorbed_id)
        if prior is not None:
            raise LineageError(
                f"id {m.absorbed_id} is already absorbed into {prior.survivor_id} at version {prior.version}",
                field=f"{f}.absorbed_id",
            )
        if m.absorbed_id not in known:
            raise LineageError(f"merge of unknown id {m.absorbed_id}", field=f"{f}.absorbed_id")
        if m.survivor_id not in known:
            raise LineageError(f"merge into unknown id {m.survivor_id}", field=f"{f}.survivor_id")
        merge_of[m.absorbed_id] = m
        new_merges.append(m)

    # cycles over the whole merge graph (stored + new): every id has at most one outgoing edge
    for i, m in enumerate(snapshot.merges):
        if m.version <= latest:
            continue
        path = [m.absorbed_id]
        cur = m.survivor_id
        while True:
            path.append(cur)
            if cur == m.absorbed_id:
                raise LineageError("merge cycle: " + " -> ".join(str(p) for p in path), field=f"merges[{i}]")
            nxt = merge_of.get(cur)
            if nxt is None or len(path) > MAX_STEPS:
                break
            cur = nxt.survivor_id

    for i, m in enumerate(snapshot.merges):
        if m.version <= latest:
            continue
        f = f"merges[{i}]"
        surv = in_snapshot.get(m.survivor_id)
        if surv is None:
            raise LineageError(
                f"survivor {m.survivor_id} is not in the snapshot's objects", field=f"{f}.survivor_id"
            )
        if surv.status is not ObjectStatus.ACTIVE:
            raise LineageError(
                f"survivor {m.survivor_id} has status {surv.status.value}; a merge needs an active survivor",
                field=f"{f}.survivor_id",
            )
        gone = in_snapshot.get(m.absorbed_id)
        if gone is not None and gone.status is ObjectStatus.ACTIVE:
            raise LineageError(
                f"absorbed id {m.absorbed_id} is still active in the snapshot's objects",
                field=f"{f}.absorbed_id",
            )

    new_splits: list[SplitEvent] = []
    split_now: set[int] = set()
    for i, s in enumerate(snapshot.splits):
        f = f"splits[{i}]"
        if s.version <= latest:
            if s not in index.splits_of.get(s.source_id, []):
                raise LineageError(
                    f"event at version {s.version} is not in the stored history (events at or "
                    f"before the latest stored version {latest} must equal what is stored)",
                    field=f,
                )
            continue
        if s.source_id not in known:
            raise LineageError(f"split of unknown id {s.source_id}", field=f"{f}.source_id")
        if s.source_id in merge_of:
            raise LineageError(
                f"id {s.source_id} is absorbed into {merge_of[s.source_id].survivor_id}; it cannot split",
                field=f"{f}.source_id",
            )
        if s.source_id in split_now:
            raise LineageError(f"id {s.source_id} is split twice in one version", field=f"{f}.source_id")
        for r in s.result_ids:
            res = in_snapshot.get(r)
            if res is None or res.status is not ObjectStatus.ACTIVE:
                raise LineageError(
                    f"split result {r} must be an active object of the snapshot", field=f"{f}.result_ids"
                )
        src = in_snapshot.get(s.source_id)
        if s.source_id not in s.result_ids and src is not None and src.status is ObjectStatus.ACTIVE:
            raise LineageError(
                f"split source {s.source_id} is not among the results but still active",
                field=f"{f}.source_id",
            )
        split_now.add(s.source_id)
        new_splits.append(s)
    return new_merges, new_splits


def _first_event(
    index: LineageIndex, c: int, after: int, upto: int, *, ended_only: bool = False
) -> Event | None:
    """The earliest event on ``c`` with ``after < version <= upto``.

    ``ended_only`` keeps only events that end ``c`` (a merge, or a split that does not keep ``c``).
    """
    best: Event | None = None
    m = index.merge_of.get(c)
    if m is not None and after < m.version <= upto:
        best = m
    for s in index.splits_of.get(c, ()):
        if after < s.version <= upto and not (ended_only and c in s.result_ids):
            if best is None or s.version <= best.version:
                best = s
            break
    return best


@dataclass(frozen=True)
class CausalPath:
    terminals: tuple[int, ...]  # sorted, distinct
    chain: tuple[int, ...]  # ids visited along the unambiguous prefix
    via_merge: bool
    via_split: bool


def follow_causal(index: LineageIndex, object_id: int, reference: int, against: int) -> CausalPath:
    """Follow lineage from ``object_id`` (referenced at ``reference``) using events ``<= against``."""
    chain = [object_id]
    via_merge = False
    via_split = False
    terminals: set[int] = set()
    start = _first_event(index, object_id, 0, min(reference, against), ended_only=True)
    frontier: list[tuple[int, int, Event | None]] = [(object_id, reference, start)]
    steps = 0
    while frontier:
        c, t, ev = frontier.pop()
        if ev is None:
            ev = _first_event(index, c, t, against)
        steps += 1
        if steps > MAX_STEPS:
            raise LineageError(f"lineage of {object_id} does not terminate", field="object_id")
        if ev is None:
            terminals.add(c)
        elif isinstance(ev, MergeEvent):
            via_merge = True
            if not via_split:
                chain.append(ev.survivor_id)
            frontier.append((ev.survivor_id, ev.version, None))
        else:
            via_split = True
            frontier.extend((r, ev.version, None) for r in ev.result_ids)
    return CausalPath(tuple(sorted(terminals)), tuple(chain), via_merge, via_split)


def index_from_events(
    merges: Iterable[MergeEvent], splits: Iterable[SplitEvent], identities: Iterable[tuple[int, int]]
) -> LineageIndex:
    idx = LineageIndex()
    for m in sorted(merges, key=lambda e: e.version):
        idx.add_merge(m)
    for s in sorted(splits, key=lambda e: e.version):
        idx.add_split(s)
    for oid, ver in identities:
        idx.add_identity(oid, ver)
    return idx
