"""The live path's fast read-outs against their slow references: splat points of every object at once
(``LabelSplats.points_by_instance`` vs ``points_of``) and the per-object caches of ``SemanticMapper``
(splat groups, fitted boxes) vs recomputing each object from scratch, while the map changes (new frames,
merges)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from mapper._threads import background_nice
from mapper.semantics import (
    GroundTruthSegmenter,
    LabelSplatConfig,
    LabelSplats,
    SemanticMapper,
    SemanticsConfig,
)
from mapper.semantics._geometry import object_box


def _T(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_points_by_instance_is_points_of_for_every_instance() -> None:
    rng = np.random.default_rng(3)
    ls = LabelSplats(LabelSplatConfig(splat_voxel=0.05, min_baseline_m=0.1))
    base = rng.uniform(0, 1, size=(800, 3))
    for view in range(10):
        pts = base[rng.choice(800, 500, replace=False)] + rng.normal(0, 0.01, size=(500, 3))
        ls.observe(pts, rng.integers(0, 5, size=500), view, _T(0.2 * view))
    assert len(ls) > 50

    def resolve(i: int) -> int:
        return 1 if i == 3 else i  # a merge: 3 was absorbed into 1

    for r in (None, resolve):
        groups = ls.points_by_instance(r)
        ids = set(ls.instance_ids(r).tolist())
        assert set(groups) == ids
        assert (3 in groups) == (r is None)
        for i in ids:
            np.testing.assert_array_equal(groups[i], ls.points_of(i, r))  # same points, same order
    assert LabelSplats().points_by_instance() == {}


def _reference_boxes(sm: SemanticMapper) -> dict[int, tuple[object, int]]:
    out = {}
    for inst in sm.instances.active():
        p = sm.splats.points_of(inst.id, sm.instances.resolve)
        if p.shape[0] >= sm.config.min_points:
            out[inst.id] = (object_box(p)[0], p.shape[0])
    return out


def test_cached_objects_equal_objects_recomputed_from_scratch(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5.0, synchronous=True))
    checked = 0
    try:
        for i in range(0, 40, 2):
            sm.add(ds[i])
            if i % 6 == 0 or i == 38:
                objs = {o.id: o for o in sm.objects() if o.from_label_splats}
                ref = _reference_boxes(sm)
                assert set(objs) == set(ref)
                for oid, o in objs.items():
                    assert o.obb == ref[oid][0] and o.points == ref[oid][1]
                    checked += 1
                assert sm.objects() == sm.objects()  # a second read (all cached) is the same
        # an explicit merge changes ids but not the splats: the caches follow it
        act = sorted(sm.instances.active(), key=lambda x: -x.views)
        a, b = act[0], act[1]
        sm.instances.merge(b.id, a.id, 1.0, 99.0)
        objs = {o.id: o for o in sm.objects() if o.from_label_splats}
        ref = _reference_boxes(sm)
        assert b.id not in objs and set(objs) == set(ref)
        for oid, o in objs.items():
            assert o.obb == ref[oid][0] and o.points == ref[oid][1]
    finally:
        sm.close()
    assert checked > 10


@pytest.mark.skipif(not hasattr(os, "getpriority"), reason="no per-thread priority on this platform")
def test_a_synchronous_mapper_does_not_nice_the_segmenter_it_waits_for(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    me = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    if background_nice() <= 0 or me >= 19:
        pytest.skip("no background nice increment to see")
    seg = GroundTruthSegmenter(sem_synthetic.layout)
    nice = {}
    for sync in (True, False):
        sm = SemanticMapper(seg, SemanticsConfig(rate_hz=5.0, synchronous=sync))
        try:
            sm.add(sem_synthetic[0])  # the worker has run (and set its priority) once a result is back
            sm._runner.wait_idle(10.0)
            tid = sm._runner._thread.native_id
            assert tid is not None
            nice[sync] = os.getpriority(os.PRIO_PROCESS, tid)
        finally:
            sm.close()
    assert nice[True] == me  # on the mapper's critical path: the mapper's own priority
    assert nice[False] == min(19, me + background_nice())
