"""Per-object quality: the current map's PSNR on each object's recent views (QualityTracker), against the
full-frame oracle; stale views re-rendered; merges; the SemanticMapper's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from mapper.semantics import GroundTruthSegmenter, SemanticMapper, SemanticsConfig
from mapper.semantics._errors import SemanticsInputError
from mapper.semantics._quality import QualityTracker, quality_reference

H, W = 6, 8
K = np.array([[10.0, 0, 4], [0, 10.0, 3], [0, 0, 1]])


def _pose(i: int) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = 0.1 * i
    return T


class _Map:
    """A deterministic 'map': the rendering of view i at generation g is the observed image of view i
    plus an error that shrinks with g (and differs per pixel); pixels the prior marks unneeded are 0."""

    def __init__(self, observed: dict[int, np.ndarray]) -> None:
        self.observed = observed
        self.generation = 0
        self.calls: list[tuple[int, np.ndarray | None]] = []

    def full(self, i: int) -> np.ndarray:
        rng = np.random.default_rng(100 * i + self.generation)
        err = rng.integers(-40, 41, size=(H, W, 3)) // (1 + self.generation)
        out: np.ndarray = np.clip(self.observed[i].astype(np.int64) + err, 0, 255).astype(np.uint8)
        return out

    def render(self, T, K_, width, height, prior):  # type: ignore[no-untyped-def]
        i = round(float(T[0, 3]) / 0.1)
        out = self.full(i)
        self.calls.append((i, None if prior is None else prior[0]))
        if prior is not None:
            out[prior[0] < 0] = 0
        return out


def _views() -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], dict[int, list[tuple[int, np.ndarray]]]]:
    rng = np.random.default_rng(7)
    obs = {i: rng.integers(0, 256, size=(H, W, 3)).astype(np.uint8) for i in range(4)}
    depth = {i: np.full((H, W), 1.0 + i, np.float32) for i in range(4)}
    masks: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i in range(4):
        a = np.zeros((H, W), bool)
        a[:, : 3 + i % 2] = True  # instance 1: 18 or 24 pixels
        b = np.zeros((H, W), bool)
        b[:, 5:] = True  # instance 2: 18 pixels
        tiny = np.zeros((H, W), bool)
        tiny[0, 4] = True  # instance 3: 1 pixel, under min_pixels
        masks[i] = [(1, a), (2, b), (3, tiny)]
    return obs, depth, masks


def test_quality_is_the_current_maps_psnr_over_the_recent_views() -> None:
    obs, depth, masks = _views()
    m = _Map(obs)
    q = QualityTracker(window=2, min_pixels=10)
    for i in range(4):
        q.add_view(i, 0.5 * i, _pose(i), K, obs[i], depth[i], masks[i])
    assert q.quality(1).psnr_db is None  # recorded, never rendered
    # window 2 of 4 views along a line: the newest and the farthest viewpoint from it stay (1 and 2 went)
    assert sorted(v.index for v in q.views()) == [0, 3]
    for g in (0, 3):
        m.generation = g
        assert q.refresh(m.render, g) == 2 and not q.stale(g)
        for iid in (1, 2):
            ref = quality_reference([(m.full(i), obs[i], dict(masks[i])[iid]) for i in (0, 3)])
            got = q.quality(iid)
            assert got.psnr_db == pytest.approx(ref.psnr_db, abs=1e-9)
            assert (got.views, got.pixels, got.last_observed) == (2, ref.pixels, 1.5)
    assert q.quality(3).psnr_db is None and q.quality(3).views == 0
    # the map got better: the same views score higher
    m.generation = 0
    q.refresh(m.render, 10)  # re-score with the generation-0 map, stamped 10
    worse = q.quality(1).psnr_db
    m.generation = 5
    assert q.refresh(m.render, 11, max_views=1) == 1  # least recently rendered first
    assert q.refresh(m.render, 11) == 1 and q.refresh(m.render, 11) == 0
    assert q.quality(1).psnr_db > worse  # type: ignore[operator]
    # the rendering was asked only for the members' pixels: whole rays (0), or near the sensor depth
    i, prior = m.calls[-1]
    assert prior is not None
    need = dict(masks[i])[1] | dict(masks[i])[2]
    assert np.all(prior[need] == 0) and np.all(prior[~need] < 0)
    q.refresh(m.render, 12, max_views=1, window=0.3)
    i, prior = m.calls[-1]
    assert prior is not None
    need = dict(masks[i])[1] | dict(masks[i])[2]
    assert np.all(prior[need] == depth[i][need]) and np.all(prior[~need] < 0)


def test_refresh_renders_the_views_of_what_the_new_frame_saw_first() -> None:
    """A frame that observed instance 5 changed the map where 5 is: 5's older views are re-rendered before
    the least recently rendered views of other objects (with no preference, the oldest rendering first)."""
    obs, depth, _ = _views()
    m = _Map(obs)
    q = QualityTracker(window=4, min_pixels=10)
    left, right = np.zeros((H, W), bool), np.zeros((H, W), bool)
    left[:, :4], right[:, 4:] = True, True
    q.add_view(0, 0.0, _pose(0), K, obs[0], depth[0], [(4, left)])  # only object 4
    q.add_view(2, 1.0, _pose(2), K, obs[2], depth[2], [(4, left)])
    assert q.refresh(m.render, 1) == 2  # 4's views rendered at generation 1
    q.add_view(1, 0.5, _pose(1), K, obs[1], depth[1], [(5, right)])  # only object 5
    assert q.refresh(m.render, 2, max_views=1) == 1  # the new view first: 5's view at generation 2
    # a new frame of object 5 is fused (generation 3): its view 3 is new; 5's view 1 was rendered last
    q.add_view(3, 1.5, _pose(3), K, obs[3], depth[3], [(5, right)])
    assert [v.index for v in q.stale(3)] == [3, 0, 2, 1]  # no preference: the oldest rendering first
    assert [v.index for v in q.stale(3, prefer={5})] == [3, 1, 0, 2]
    assert [v.index for v in q.stale(3, prefer={4})] == [0, 2, 3, 1]
    m.calls.clear()
    assert q.refresh(m.render, 3, max_views=2, prefer={5}) == 2
    assert [i for i, _ in m.calls] == [3, 1]  # both of 5's views; 4's wait
    assert {v.index for v in q.stale(3)} == {0, 2}


def test_merge_pools_both_instances_views() -> None:
    obs, depth, masks = _views()
    m = _Map(obs)
    q = QualityTracker(window=8, min_pixels=10)
    q.add_view(0, 0.0, _pose(0), K, obs[0], depth[0], masks[0][:1])  # instance 1 only
    q.add_view(1, 0.5, _pose(1), K, obs[1], depth[1], [(2, masks[1][1][1])])  # instance 2 only
    q.add_view(2, 1.0, _pose(2), K, obs[2], depth[2], masks[2][:2])  # both
    q.refresh(m.render, 1)
    q.merge(2, 1)
    assert q.quality(2).views == 0
    q.refresh(m.render, 2)
    m2 = dict(masks[2])
    ref = quality_reference(
        [
            (m.full(0), obs[0], masks[0][0][1]),
            (m.full(1), obs[1], masks[1][1][1]),
            (m.full(2), obs[2], m2[1] | m2[2]),
        ]
    )
    got = q.quality(1)
    assert got.psnr_db == pytest.approx(ref.psnr_db, abs=1e-9) and got.views == 3 and got.pixels == ref.pixels


def test_bad_input_is_named() -> None:
    q = QualityTracker(min_pixels=10)
    with pytest.raises(SemanticsInputError) as e:
        q.add_view(0, 0.0, np.eye(4), K, np.zeros((H, W, 3), np.uint8), np.zeros((H + 1, W), np.float32), [])
    assert e.value.field == "depth"
    with pytest.raises(SemanticsInputError) as e:
        QualityTracker(window=0)
    assert e.value.field == "window"
    obs, depth, masks = _views()
    v = q.add_view(0, 0.0, _pose(0), K, obs[0], depth[0], masks[0])
    assert v is not None
    with pytest.raises(SemanticsInputError) as e:
        v.score(np.zeros((H, W + 1, 3), np.uint8), 1)
    assert e.value.field == "rendered"


class _CountingMap:
    """Map hooks over a ground-truth 'map' whose rendering error falls as frames are fused."""

    def __init__(self, ds) -> None:  # type: ignore[no-untyped-def]
        self.by_pose = {f.T_world_cam.tobytes(): f.color for f in ds}
        self.fused = 0

    def generation(self) -> int:
        return self.fused

    def surface_depth(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        return None

    def render_color(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        c = self.by_pose[np.asarray(T_world_cam, np.float64).tobytes()].astype(np.int64)
        return np.clip(c + 60 // (1 + self.fused), 0, 255).astype(np.uint8)


def test_semantic_mapper_publishes_the_current_maps_quality(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    hooks = _CountingMap(ds)
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout),
        SemanticsConfig(rate_hz=5, synchronous=True, quality_refresh_views=1),
        hooks=hooks,
    )
    try:
        for f in ds:
            sm.add(f, process=False)
            hooks.fused += 1  # the geometric mapper fused the frame
            sm.process_ready()
        assert sm.quality.stale(hooks.fused)  # one refresh per segmentation: not all caught up
        sm.finish()  # re-renders every stale view
        assert not sm.quality.stale(hooks.fused)
        objs = [o for o in sm.objects() if o.quality.psnr_db is not None]
        assert len(objs) >= 4
        # every published PSNR is the final map's (error 60 // 41 = at most 1 grey level: >= 48.13 dB),
        # not a stale rendering's (error >= 2 grey levels: <= 42.1 dB)
        for o in objs:
            assert o.quality.psnr_db >= 20 * np.log10(255.0) - 1e-6  # type: ignore[operator]
            assert 1 <= o.quality.views <= sm.config.quality_window
    finally:
        sm.close()


def test_surface_completion_matches_its_reference_and_its_rule() -> None:
    from mapper.semantics._completion import (
        CompletionConfig,
        complete_surfaces,
        complete_surfaces_reference,
    )
    from scene_model import OBB

    rng = np.random.default_rng(3)
    # two objects side by side: a 0.4 m cube at x=0 (id 1) and one at x=0.6 (id 2), splats on their tops only
    boxes = {
        1: OBB(center=(0.0, 0.0, 0.2), extent=(0.4, 0.4, 0.4)),
        2: OBB(center=(0.6, 0.0, 0.2), extent=(0.4, 0.4, 0.4)),
    }
    top = rng.uniform(-0.2, 0.2, size=(300, 2))
    splats = np.concatenate(
        [np.c_[top, np.full(300, 0.4)], np.c_[top + np.array([0.6, 0.0]), np.full(300, 0.4)]]
    ).astype(np.float64)
    ids = np.r_[np.full(300, 1), np.full(300, 2)].astype(np.int64)
    # the fused surface: the cubes' sides, the floor around them and a wall 1 m away
    side = np.c_[np.full(400, 0.2), rng.uniform(-0.2, 0.2, 400), rng.uniform(0.0, 0.4, 400)]
    floor = np.c_[rng.uniform(-0.5, 1.1, 400), rng.uniform(-0.6, 0.6, 400), np.zeros(400)]
    wall = np.c_[np.full(200, 1.5), rng.uniform(-0.5, 0.5, 200), rng.uniform(0.0, 1.0, 200)]
    surface = np.concatenate([side, side + np.array([0.2, 0.0, 0.0]), floor, wall, splats[:50]])
    cfg = CompletionConfig(margin=0.02, reach=0.3)
    got = complete_surfaces(surface, splats, ids, boxes, 0.02, cfg)
    ref = complete_surfaces_reference(surface, splats, ids, boxes, 0.02, cfg)
    np.testing.assert_allclose(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    pts, owner = got
    assert len(pts) > 50
    # never the wall (no box), never a point a splat already labels, one point per 2 cm cell
    assert not np.any(pts[:, 0] > 1.2)
    from scipy.spatial import cKDTree

    assert np.all(cKDTree(splats).query(pts)[0] > 0.02)
    from mapper.semantics import voxel_keys

    assert np.unique(voxel_keys(pts, 0.02)).size == len(pts)
    # every point is inside its owner's box grown by the margin, and its nearest splat is its owner's
    for p, o in zip(pts, owner, strict=True):
        c = np.asarray(boxes[int(o)].center)
        assert np.all(np.abs(p - c) <= 0.2 + 0.02 + 1e-9)
        assert ids[cKDTree(splats).query(p)[1]] == o
    assert set(owner.tolist()) == {1, 2}


def test_view_scores_and_predictions_match_full_frame_references() -> None:
    """Each published view score is the latest rendering's masked error, its prediction the error of the
    rendering made before the view was fused: both against full-frame renders (``masked_sse``); the pooled
    PSNR is the view scores' pooled; a member recorded without a prediction has none."""
    from mapper.semantics._quality import masked_sse, psnr_from_sse

    obs, depth, masks = _views()
    m = _Map(obs)
    q = QualityTracker(window=4, min_pixels=10)
    predictions = {}
    for i in range(3):
        m.generation = i  # the map before it fused frame i
        predictions[i] = m.full(i)
        q.add_view(i, 0.5 * i, _pose(i), K, obs[i], depth[i], masks[i], predicted=(predictions[i], i))
    q.add_view(3, 1.5, _pose(3), K, obs[3], depth[3], masks[3])  # no prediction made
    m.generation = 6
    q.refresh(m.render, 6)
    for iid in (1, 2):
        got = q.quality(iid, generation=6)
        assert got.generation == 6 and len(got.view_scores) == got.views == 4
        assert sum(s.pixels for s in got.view_scores) == got.pixels
        for s in got.view_scores:
            mask = dict(masks[s.view])[iid]
            ref_sse, ref_n = masked_sse(m.full(s.view), obs[s.view], mask)
            assert (s.pixels, s.generation, s.timestamp) == (ref_n, 6, 0.5 * s.view)
            assert s.sse == pytest.approx(ref_sse, rel=1e-12)
            if s.view == 3:
                assert s.predicted_sse is None and s.predicted_generation is None
            else:
                pred_sse, _ = masked_sse(predictions[s.view], obs[s.view], mask)
                assert s.predicted_sse == pytest.approx(pred_sse, rel=1e-12)
                assert s.predicted_generation == s.view
                assert s.predicted_sse > s.sse  # the map before the view renders it worse (error / (1 + g))
        pooled = psnr_from_sse(sum(s.sse for s in got.view_scores), got.pixels)
        assert got.psnr_db == pytest.approx(pooled, abs=1e-9)
    # a caller whose generation is behind a rendering publishes none
    assert q.quality(1, generation=5).generation is None
    # the prediction must be the colour image's shape
    with pytest.raises(SemanticsInputError) as e:
        q.add_view(9, 9.0, _pose(9), K, obs[0], depth[0], masks[0], predicted=(obs[0][:, :4], 0))
    assert e.value.field == "predicted"


def test_a_merge_keeps_one_prediction_per_pixel_and_withholds_scores_until_re_rendered() -> None:
    from mapper.semantics._quality import masked_sse

    obs, depth, _ = _views()
    m = _Map(obs)
    q = QualityTracker(window=8, min_pixels=10)
    m.generation = 1
    pred = m.full(2)
    a = np.zeros((H, W), bool)
    a[:, :5] = True
    b = np.zeros((H, W), bool)
    b[:, 3:] = True  # overlaps a in columns 3-4
    q.add_view(2, 1.0, _pose(2), K, obs[2], depth[2], [(1, a), (2, b)], predicted=(pred, 1))
    m.generation = 2
    q.refresh(m.render, 2)
    q.merge(2, 1)
    merged = q.quality(1, generation=2)
    assert merged.views == 1 and merged.view_scores == ()  # the pooled error of two parts: not a view's
    q.refresh(m.render, 3)
    got = q.quality(1, generation=3).view_scores
    assert len(got) == 1 and got[0].pixels == int((a | b).sum())
    ref, _ = masked_sse(pred, obs[2], a | b)
    assert got[0].predicted_sse == pytest.approx(ref, rel=1e-12) and got[0].predicted_generation == 1


class _FusingMap(_CountingMap):
    """``_CountingMap`` that records every rendering with the fused count it was made at."""

    def __init__(self, ds) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ds)
        self.rendered: list[tuple[int, np.ndarray]] = []

    def render_color(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        out = super().render_color(T_world_cam, K, width, height, prior)
        self.rendered.append((self.fused, out))
        return out


def test_the_semantic_mapper_predicts_each_segmented_frame_before_it_is_fused(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    """``predict_frame`` (the geometric mapper's before_fuse hook) renders a due frame by the map that has
    not fused it; the frame's quality view publishes that prediction's error beside its later renderings'."""
    ds = sem_synthetic
    hooks = _FusingMap(ds)
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout),
        SemanticsConfig(rate_hz=5, synchronous=True, quality_refresh_views=2),
        hooks=hooks,
    )
    frames = [ds[i] for i in range(12)]
    try:
        assert sm.predicts()
        predicted: dict[int, int] = {}
        for f in frames:
            K_ = f.intrinsics.matrix()
            n = len(hooks.rendered)
            if sm.predict_frame(f, f.T_world_cam, K_):
                assert hooks.rendered[n][0] == hooks.fused  # rendered by the map before the frame
                predicted[f.index] = hooks.fused
            sent = sm.add(f, process=False)
            assert sent == (f.index in predicted)  # exactly the frames due for segmentation
            hooks.fused += 1
            sm.process_ready()
        sm.finish()
        assert len(predicted) >= 5 and sm.predictions == len(predicted)
        objs = [o for o in sm.objects() if o.quality.view_scores]
        assert objs
        seen = 0
        for o in objs:
            assert o.quality.generation == hooks.fused
            for s in o.quality.view_scores:
                assert s.predicted_generation == predicted[s.view]
                # the map's error falls as it fuses (+60 // (1 + fused) grey levels): prediction worse
                assert s.predicted_sse is not None and s.predicted_sse > s.sse
                seen += 1
        assert seen >= len(objs)
        # off: nothing rendered before fusion, no prediction published
        off = SemanticMapper(
            GroundTruthSegmenter(ds.layout),
            SemanticsConfig(rate_hz=5, synchronous=True, quality_predict=False),
            hooks=_FusingMap(ds),
        )
        try:
            assert not off.predicts() and not off.predict_frame(frames[0], frames[0].T_world_cam, K)
        finally:
            off.close()
    finally:
        sm.close()


def test_baseline_scores_match_full_frame_references_and_merge_per_pixel() -> None:
    """A view recorded with held baselines' renderings publishes each one's masked error
    (``ViewScore.baselines``, against ``masked_sse`` of the full frame), keyed and with its generation; a
    view recorded without one has none; a merge keeps one colour per pixel of the union; bad input is named."""
    from mapper.semantics._quality import masked_sse

    obs, depth, masks = _views()
    m = _Map(obs)
    q = QualityTracker(window=4, min_pixels=10)
    base: dict[int, dict[str, np.ndarray]] = {}
    for i in range(3):
        m.generation = 1  # the map frozen at generation 1 ("m1"); view 2 also by one frozen at 2 ("m2")
        base[i] = {"m1": m.full(i)}
        held = [("m1", base[i]["m1"], 1)]
        if i == 2:
            m.generation = 2
            base[i]["m2"] = m.full(i)
            held.append(("m2", base[i]["m2"], 2))
        m.generation = 2 + i
        q.add_view(i, 0.5 * i, _pose(i), K, obs[i], depth[i], masks[i], (m.full(i), 2 + i), baselines=held)
    q.add_view(3, 1.5, _pose(3), K, obs[3], depth[3], masks[3])  # no baseline held
    m.generation = 9
    q.refresh(m.render, 9)
    for iid in (1, 2):
        got = q.quality(iid, generation=9)
        assert len(got.view_scores) == 4
        for s in got.view_scores:
            mask = dict(masks[s.view])[iid]
            want = base.get(s.view, {})
            assert [b.key for b in s.baselines] == sorted(want)
            for b in s.baselines:
                ref, _ = masked_sse(want[b.key], obs[s.view], mask)
                assert b.sse == pytest.approx(ref, rel=1e-12) and b.generation == int(b.key[1])
    # a merge: one baseline colour per pixel of the union
    q2 = QualityTracker(window=8, min_pixels=10)
    a = np.zeros((H, W), bool)
    a[:, :5] = True
    b = np.zeros((H, W), bool)
    b[:, 3:] = True
    m.generation = 1
    img = m.full(2)
    q2.add_view(2, 1.0, _pose(2), K, obs[2], depth[2], [(1, a), (2, b)], baselines=[("m1", img, 1)])
    q2.merge(2, 1)
    q2.refresh(m.render, 3)
    (s,) = q2.quality(1, generation=3).view_scores
    ref, n = masked_sse(img, obs[2], a | b)
    assert s.pixels == n and len(s.baselines) == 1 and s.baselines[0].sse == pytest.approx(ref, rel=1e-12)
    q2.forget(1)
    assert q2.views() == []
    with pytest.raises(SemanticsInputError) as e:
        q.add_view(9, 9.0, _pose(9), K, obs[0], depth[0], masks[0], baselines=[("m1", obs[0][:, :4], 0)])
    assert e.value.field == "baselines[0]"
    with pytest.raises(SemanticsInputError) as e:
        q.add_view(9, 9.0, _pose(9), K, obs[0], depth[0], masks[0], baselines=[("", obs[0], 0)])
    assert e.value.field == "baselines[0]"
