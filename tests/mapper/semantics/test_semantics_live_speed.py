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


def test_viewpoint_distances_is_the_pairwise_viewpoint_distance() -> None:
    from scipy.spatial.transform import Rotation

    from mapper.semantics._quality import viewpoint_distance, viewpoint_distances

    rng = np.random.default_rng(5)
    Ts = []
    for _ in range(9):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix()
        T[:3, 3] = rng.uniform(-3, 3, 3)
        Ts.append(T)
    Ts.append(Ts[2].copy())  # the same viewpoint twice: distance 0 (arccos at the clip)
    for m in (1.0, 0.3):
        D = viewpoint_distances(Ts, m)
        ref = np.array(
            [
                [viewpoint_distance(a, b, m) if i != j else 0.0 for j, b in enumerate(Ts)]
                for i, a in enumerate(Ts)
            ]
        )
        np.testing.assert_allclose(D, ref, atol=1e-9)


def test_the_kept_views_are_those_of_the_pairwise_rule() -> None:
    """``QualityTracker._trim`` (distance matrix) keeps the views the pairwise loop keeps."""
    import math

    from scipy.spatial.transform import Rotation

    from mapper.semantics._quality import QualityTracker, viewpoint_distance

    class Reference(QualityTracker):
        def _trim(self, iid: int) -> None:
            dq = self._of[iid]
            while len(dq) > self.window:
                ids = list(dq)
                cams = [self._views[i].T for i in ids]
                best, victim = math.inf, ids[0]
                for a in range(len(ids) - 1):
                    d = sorted(viewpoint_distance(cams[a], cams[b]) for b in range(len(ids)) if b != a)
                    score = d[0] + (d[1] if len(d) > 1 else d[0])
                    if score < best - 1e-9:
                        best, victim = score, ids[a]
                dq.remove(victim)
                self._detach(iid, victim)

    rng = np.random.default_rng(11)
    fast, ref = QualityTracker(window=4), Reference(window=4)
    h, w = 12, 16
    color = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = np.ones((h, w), np.float32)
    for k in range(40):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix()
        T[:3, 3] = rng.uniform(-1, 1, 3) if k % 7 else np.zeros(3)  # some views share a viewpoint
        masks = []
        for iid in rng.choice(5, size=2, replace=False).tolist():
            m = np.zeros((h, w), bool)
            m[rng.integers(0, 6) :, rng.integers(0, 8) :] = True
            masks.append((iid, m))
        for q in (fast, ref):
            q.add_view(k, float(k), T, np.eye(3), color, depth, masks)
        assert {i: list(v) for i, v in fast._of.items()} == {i: list(v) for i, v in ref._of.items()}
    assert max(len(v) for v in fast._of.values()) == 4


def test_completed_points_of_an_object_follow_merges(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    sm = SemanticMapper(GroundTruthSegmenter(sem_synthetic.layout), SemanticsConfig(synchronous=True))
    try:
        a, b, c = (sm.instances._new(0.0).id for _ in range(3))
        sm.instances.merge(b, a, 1.0, 1.0)  # b -> a
        rng = np.random.default_rng(0)
        sm.completed_points = rng.normal(size=(50, 3))
        sm.completed_ids = rng.choice([a, b, c], size=50).astype(np.int64)
        for iid in (a, c):
            want = sm.completed_points[[sm.instances.resolve(int(i)) == iid for i in sm.completed_ids]]
            np.testing.assert_array_equal(sm.completed_of(iid), want)
        assert sm.completed_of(b).shape == (0, 3)
    finally:
        sm.close()
