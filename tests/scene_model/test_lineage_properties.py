"""Hypothesis: random merge/split/remove sequences, resolved through the store, agree with a
forward-simulation reference, never resolve to an absorbed id in causal mode and never to a
survivor of a merge published after the version resolved against."""

from __future__ import annotations

import uuid

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scene_model import (
    MergeEvent,
    ObjectStatus,
    ResolveStatus,
    SceneModel,
    SceneStore,
    SplitEvent,
    evolve_snapshot,
    make_snapshot,
)


def _draw_history(data: st.DataObject, scene_id: str) -> list[SceneModel]:
    snaps = [make_snapshot(1, data.draw(st.integers(3, 7), label="n0"), scene_id=scene_id)]
    for _ in range(data.draw(st.integers(1, 6), label="versions")):
        prev = snaps[-1]
        free = sorted(o.id for o in prev.objects if o.status is ObjectStatus.ACTIVE)
        next_id = max(o.id for o in prev.objects) + 1
        merges: list[tuple[int, int]] = []
        splits: list[tuple[int, tuple[int, ...]]] = []
        removed: list[int] = []
        survivors: set[int] = set()
        for _ in range(data.draw(st.integers(0, 2), label="merges")):
            cand = [i for i in free if i not in survivors]
            if len(cand) < 2:
                break
            a = data.draw(st.sampled_from(cand), label="absorbed")
            s = data.draw(st.sampled_from([i for i in free if i != a]), label="survivor")
            merges.append((a, s))
            free.remove(a)
            survivors.add(s)
        if data.draw(st.booleans(), label="split?"):
            cand = [i for i in free if i not in survivors]
            if cand:
                src = data.draw(st.sampled_from(cand), label="source")
                keep = data.draw(st.booleans(), label="keep source")
                n_new = data.draw(st.integers(1 if keep else 2, 2), label="new ids")
                new = tuple(range(next_id, next_id + n_new))
                next_id += n_new
                splits.append((src, ((src, *new) if keep else new)))
                free.remove(src)
        if data.draw(st.booleans(), label="remove?"):
            cand = [i for i in free if i not in survivors]
            if cand:
                removed.append(data.draw(st.sampled_from(cand), label="removed"))
        snaps.append(evolve_snapshot(prev, changed=1, merges=merges, splits=splits, removed=removed))
    return snaps


def _reference_causal(
    snaps: list[SceneModel], oid: int, r: int, a: int
) -> tuple[ResolveStatus, tuple[int, ...]]:
    """Forward simulation from the reference's version to ``a``, one version at a time."""
    if not any(s.object(oid) is not None for s in snaps[:r]):
        return ResolveStatus.UNKNOWN, ()
    merges: list[MergeEvent] = list(snaps[a - 1].merges)
    splits: list[SplitEvent] = list(snaps[a - 1].splits)
    ended = [m.version for m in merges if m.absorbed_id == oid and m.version <= r]
    ended += [s.version for s in splits if s.source_id == oid and s.version <= r and oid not in s.result_ids]
    start = min(ended) - 1 if ended else r
    cur = {oid}
    for u in range(start + 1, a + 1):
        nxt: set[int] = set()
        for x in cur:
            m = [e for e in merges if e.version == u and e.absorbed_id == x]
            sp = [e for e in splits if e.version == u and e.source_id == x]
            if m:
                nxt.add(m[0].survivor_id)
            elif sp:
                nxt.update(sp[0].result_ids)
            else:
                nxt.add(x)
        cur = nxt
    if len(cur) > 1:
        return ResolveStatus.AMBIGUOUS, tuple(sorted(cur))
    (t,) = cur
    obj = snaps[a - 1].object(t)
    if obj is None or obj.status is not ObjectStatus.ACTIVE:
        return ResolveStatus.DANGLING, ()
    return ResolveStatus.RESOLVED, (t,)


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_causal_resolution_matches_the_reference(store: SceneStore, data: st.DataObject) -> None:
    scene_id = f"h{uuid.uuid4().hex[:10]}"  # one scene per example in the same store
    snaps = _draw_history(data, scene_id)
    for s in snaps:
        store.publish(s)
    n = len(snaps)
    ids = [*sorted({o.id for s in snaps for o in s.objects}), 10_000]
    for _ in range(12):
        oid = data.draw(st.sampled_from(ids), label="id")
        r = data.draw(st.integers(1, n), label="reference")
        a = data.draw(st.integers(r, n), label="against")
        res = store.resolve(oid, r, "causal", against_version=a, scene_id=scene_id)
        status, cands = _reference_causal(snaps, oid, r, a)
        assert res.status is status, (oid, r, a, res)
        at_a = snaps[a - 1]
        absorbed_by_a = {m.absorbed_id for m in at_a.merges}
        if status is ResolveStatus.RESOLVED:
            assert res.resolved_id == cands[0]
            assert res.resolved_id not in absorbed_by_a  # never an absorbed id
            obj = at_a.object(cands[0])
            assert obj is not None and obj.status is ObjectStatus.ACTIVE and res.object == obj
            # never a future survivor: each hop is a merge published at or before `a`
            hops = set(zip(res.chain, res.chain[1:], strict=False))
            assert hops <= {(m.absorbed_id, m.survivor_id) for m in at_a.merges}
        elif status is ResolveStatus.AMBIGUOUS:
            assert res.candidates == cands and res.resolved_id is None
        else:
            assert res.resolved_id is None
        lat = store.resolve(oid, r, "latest", against_version=a, scene_id=scene_id)
        if lat.status is ResolveStatus.RESOLVED:
            o = at_a.object(oid)
            assert lat.resolved_id == oid and o is not None and o.status is ObjectStatus.ACTIVE
        fro = store.resolve(oid, r, "frozen", against_version=a, scene_id=scene_id)
        if fro.status is ResolveStatus.RESOLVED:
            assert fro.object == snaps[r - 1].object(oid)
