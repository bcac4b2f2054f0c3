"""Publishing into the real store (SQLite file and PostgreSQL), live mapping, per-object quality."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset
from mapper.semantics import (
    FusionHooks,
    GroundTruthSegmenter,
    LiveConfig,
    MapState,
    PublishConfig,
    ScenePublisher,
    SemanticMapper,
    SemanticsConfig,
    SemanticsInputError,
    run_live_mapping,
    start_live_mapping,
)
from scene_model import AABB, ObjectStatus, ResolveMode, ResolveStatus, open_store

BOX = AABB(min=(0.0, 0.0, 0.0), max=(6.0, 5.0, 2.7))


def test_publisher_versions_and_merge_lineage(store, sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5, synchronous=True))
    pub = ScenePublisher(store, PublishConfig(interval_s=1.0))
    try:
        published = []
        for f in ds:
            sm.add(f)
            v = pub.maybe_publish(sm, f.timestamp, MapState(BOX))
            if v is not None:
                published.append((v, f.timestamp))
        # dataset clock at 10 fps: t = 0, 1, 2, 3 s
        assert [v for v, _ in published] == [1, 2, 3, 4]
        assert [t for _, t in published] == [0.0, 1.0, 2.0, 3.0]
        # force an explicit merge of two active instances and publish it
        a, b = sorted(i.id for i in sm.instances.active())[:2]
        sm.instances.merge(b, a, 0.8, 3.9)
        v = pub.maybe_publish(sm, 3.9, MapState(BOX), force=True)
    finally:
        sm.close()
    snap = store.latest()
    assert snap.version == v == 5
    assert snap.object(b).status is ObjectStatus.ABSORBED
    assert any(m.absorbed_id == b and m.survivor_id == a and m.version == 5 for m in snap.merges)
    r = store.resolve(b, at_version=4, mode=ResolveMode.CAUSAL)
    assert r.status is ResolveStatus.RESOLVED and r.resolved_id == a and r.via_merge
    labels = sorted(o.label for o in snap.active_objects)
    assert "chair" in labels and labels.count("chair") == 2
    for o in snap.active_objects:
        assert o.aabb.min[2] >= -0.1 and 0.0 <= o.coverage <= 1.0
    # a publisher on the same store continues the version sequence
    assert ScenePublisher(store).version == 5


def test_quality_rises_when_objects_are_re_observed_from_new_viewpoints() -> None:
    from mapper._fusion import FusionConfig, TSDFFusion

    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(320, 240)
    ds = SyntheticDataset(intrinsics=K, trajectory=OrbitTrajectory(frames=40, revolutions=0.2, fps=10.0))
    # noise-weighted fusion gives a far surface ~0.01 weight per view: lower the raycast threshold
    fusion = TSDFFusion(FusionConfig(voxel_size=0.04, raycast_weight_threshold=0.01, weighting="uniform"))
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout),
        SemanticsConfig(rate_hz=10, synchronous=True, quality_window=3),
        hooks=FusionHooks(fusion),
    )
    frames = list(ds)
    try:

        def run(fs: list) -> dict[int, float]:  # type: ignore[type-arg]
            for f in fs:
                sm.add(f, process=False)
                fusion.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
                sm.process_ready()
            sm.refresh_quality()  # what the reinspect mission calls before reading
            assert not sm.quality.stale(fusion.frames)
            return {o.id: o.quality.psnr_db for o in sm.objects() if o.quality.psnr_db is not None}

        before = run(frames[:6])  # a first glance: 3 segmented views
        after = run(frames[6:])  # the rest of the arc, new viewpoints
        q = next(o for o in sm.objects() if o.quality.psnr_db is not None).quality
    finally:
        sm.close()
    both = sorted(set(before) & set(after))
    assert len(both) >= 3
    gains = [after[k] - before[k] for k in both]
    print("re-observation gains (dB):", [round(g, 2) for g in gains])
    assert np.median(gains) > 0.5 and sum(g > 0 for g in gains) >= 0.7 * len(gains), gains
    assert 1 <= q.views <= 3 and q.pixels > 0 and q.last_observed is not None


def test_run_live_mapping_publishes_while_it_runs(sqlite_url) -> None:  # type: ignore[no-untyped-def]
    cfg = LiveConfig(
        synthetic_size=(320, 240),
        synthetic_frames=36,
        pace=None,
        fusion_voxel=0.05,
        gaussians=False,
        mapper_overrides={"fusion": {"weighting": "uniform"}},
        publish=PublishConfig(interval_s=0.5),
    )
    seen: list[int] = []
    res = run_live_mapping(None, sqlite_url, threading.Event(), cfg, on_version=seen.append)
    assert res.frames == 36 and not res.stopped
    # 36 frames at 30 fps = 1.2 s of dataset time: versions at 0, 0.5, 1.0 and a final one
    assert res.versions == seen == [1, 2, 3, 4]
    st = open_store(sqlite_url)
    try:
        snap = st.latest()
        assert snap.version == 4 and len(snap.active_objects) >= 4
        assert snap.robot is not None and snap.mapper.frames == 36
        assert snap.bounds.aabb.max[0] > 3.0
        assert any(o.quality.psnr_db is not None for o in snap.active_objects)
        first = st.at_version(1)
        assert len(first.objects) <= len(snap.objects)
        # the mesh artefact rides with the versions (first one, then the final one); no Gaussians here
        mesh = st.get_artifact("mesh")
        assert mesh is not None and mesh.version == 4 and mesh.data.startswith(b"ply\n")
        assert b"element face" in mesh.data[:400] and st.get_artifact("gaussians") is None
    finally:
        st.close()
    assert res.segmenter is not None and res.segmenter.completed >= 2


def test_start_live_mapping_stops_on_request(sqlite_url) -> None:  # type: ignore[no-untyped-def]
    cfg = LiveConfig(
        synthetic_size=(320, 240),
        synthetic_frames=240,
        pace=1.0,
        mapper_overrides={
            "fusion": {"weighting": "uniform"},
            "gaussians": {"render_width": 320, "render_height": 240},
        },
        publish=PublishConfig(interval_s=0.2, clock="wall"),
    )
    h = start_live_mapping(None, sqlite_url, cfg)
    for _ in range(600):  # until the first version is out (start-up takes seconds on a loaded machine)
        if h.versions or not h.thread.is_alive():
            break
        threading.Event().wait(0.1)
    h.stop()
    res = h.join(30)
    assert res is not None and res.stopped and 0 < res.frames < 240
    assert res.versions and res.versions == h.versions
    st = open_store(sqlite_url)
    try:
        snap = st.latest()
        # the mapper's Gaussians ran in the background and their count is published
        assert snap.version == res.versions[-1] and snap.mapper.frames == res.frames
    finally:
        st.close()


def test_background_integration_matches_the_state_it_publishes(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout, latency_s=0.02),
        SemanticsConfig(rate_hz=5, background_integration=True),
    )
    try:
        for f in ds:
            assert sm.add(f) in (True, False)  # returns at once; integration happens in its thread
            threading.Event().wait(0.01)
        sm.finish()
        assert sm.segmentations == sm.stats().completed > 0
        assert len(sm.objects()) >= 5
    finally:
        sm.close()


def test_published_objects_carry_measured_attributes(store, sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    """The publish step measures colour (observed pixels, median in CIELAB), size and support; the colour
    names agree with the name of the layout's colour for most objects matched by box overlap."""
    from eval_corpus import box_iou
    from scene_model import dominant_color
    from scene_model._attributes import linear_to_srgb

    ds = sem_synthetic
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5, synchronous=True))
    pub = ScenePublisher(store, PublishConfig(interval_s=1.0))
    try:
        for f in ds:
            sm.add(f)
            pub.maybe_publish(sm, f.timestamp, MapState(BOX))
        pub.maybe_publish(sm, 4.0, MapState(BOX), force=True)
    finally:
        sm.close()
    snap = store.latest()
    assert snap.schema_version == "1.1"
    active = snap.active_objects
    assert active and all(o.attributes is not None and o.attributes.size is not None for o in active)
    assert all(o.attributes.support is not None for o in active)  # type: ignore[union-attr]
    agree = total = 0
    for o in active:
        gt = max(ds.layout.objects, key=lambda g: box_iou(g.aabb(), o.aabb))
        named = dominant_color([tuple(linear_to_srgb(c) for c in gt.color)])
        want = named.name if named is not None else None
        col = o.attributes.color  # type: ignore[union-attr]
        if want and col is not None and box_iou(gt.aabb(), o.aabb) > 0.2:
            total += 1
            agree += col.name == want
    print(f"colour agreement {agree}/{total}")
    assert total >= 3 and agree / total >= 0.6, (agree, total)


def test_a_merge_chain_pending_at_once_names_the_final_survivor(store, sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5, synchronous=True))
    pub = ScenePublisher(store, PublishConfig(interval_s=1.0))
    try:
        for f in ds:
            sm.add(f)
        v0 = pub.maybe_publish(sm, 4.0, MapState(BOX), force=True)
        a, b, c = sorted(i.id for i in sm.instances.active())[:3]
        sm.instances.merge(a, b, 0.8, 4.1)  # a -> b, then b -> c before anything is published
        sm.instances.merge(b, c, 0.8, 4.2)
        v = pub.maybe_publish(sm, 4.3, MapState(BOX), force=True)  # raised LineageError (b absorbed)
    finally:
        sm.close()
    snap = store.latest()
    assert v0 is not None and v == snap.version == v0 + 1
    assert snap.object(a).status is snap.object(b).status is ObjectStatus.ABSORBED
    events = {(m.absorbed_id, m.survivor_id) for m in snap.merges if m.version == v}
    assert events == {(a, c), (b, c)}
    assert store.resolve(a, at_version=v0, mode=ResolveMode.CAUSAL).resolved_id == c


def test_a_merge_whose_survivor_is_gone_by_the_publish_is_not_published(store, sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    """b merged into a, then a left the active set (split, as the tracker marks it) before the next publish:
    the merge has no active survivor, so the version publishes without it (b reads as removed) instead of
    the store refusing the snapshot (LineageError, which stopped a live mapper in the robot loop)."""
    ds = sem_synthetic
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5, synchronous=True))
    pub = ScenePublisher(store, PublishConfig(interval_s=1.0))
    try:
        for f in ds:
            sm.add(f)
        v0 = pub.maybe_publish(sm, 4.0, MapState(BOX), force=True)
        a, b = sorted(i.id for i in sm.instances.active())[:2]
        sm.instances.merge(b, a, 0.8, 4.1)
        sm.instances.instances[a].status = ObjectStatus.REMOVED  # a split / removal of the survivor
        v = pub.maybe_publish(sm, 4.3, MapState(BOX), force=True)
        sm.instances.instances[a].status = ObjectStatus.ACTIVE  # back with points: publishes as active
        v2 = pub.maybe_publish(sm, 4.5, MapState(BOX), force=True)
    finally:
        sm.close()
    assert v0 is not None and v == v0 + 1 and v2 == v0 + 2
    snap = store.at_version(v)
    assert snap.object(a).status is ObjectStatus.REMOVED and snap.object(b).status is ObjectStatus.REMOVED
    assert not [m for m in snap.merges if m.version == v]
    later = store.latest()
    assert later.object(a).status is ObjectStatus.ACTIVE and not [m for m in later.merges if m.version == v2]


class _LiveRoom:
    """A live ``FrameStream`` (no length, poses as a stream) over the bundled room's frames, whose frame
    times start at 0 like a ROS 2 source's; ``capture_time`` puts them on the robot's clock."""

    name = "live-room"

    def __init__(self, ds, origin: float) -> None:  # type: ignore[no-untyped-def]
        from mapper._poses import ExternalPoses

        self.ds, self.origin = ds, origin
        self.poses = ExternalPoses(list(ds.reference_trajectory()))

    def start(self) -> None:
        pass

    def wait_ready(self, stop=None):  # type: ignore[no-untyped-def]
        return self.ds.intrinsics

    def external_poses(self):  # type: ignore[no-untyped-def]
        return self.poses

    def frames(self, stop=None):  # type: ignore[no-untyped-def]
        for i in range(len(self.ds)):
            yield self.ds[i]

    def capture_time(self, t: float) -> float:
        return self.origin + t

    def close(self) -> None:
        pass


def test_a_live_sources_robot_pose_is_stamped_on_the_robots_clock(sqlite_url) -> None:  # type: ignore[no-untyped-def]
    """The published robot pose of a live source carries the newest fused frame's capture time on the
    source's clock (``capture_time``), so a reader on that clock (the reinspect report) can tell which
    frames the map holds; a dataset's stays its own time."""
    from mapper._stream import FrameStream
    from mapper.semantics._live import resolve_source

    cfg = LiveConfig(
        synthetic_size=(160, 120),
        synthetic_frames=12,
        pace=None,
        fusion_voxel=0.05,
        gaussians=False,
        publish=PublishConfig(interval_s=0.2),
    )
    origin = 1_766_600_000.0
    live = _LiveRoom(resolve_source(None, cfg), origin)
    assert isinstance(live, FrameStream)
    res = run_live_mapping(live, sqlite_url, threading.Event(), cfg)
    assert res.frames == 12
    st = open_store(sqlite_url)
    try:
        snap = st.latest()
        assert snap.robot is not None
        last = live.ds[11].timestamp
        assert snap.robot.timestamp == pytest.approx(origin + last, abs=1e-3)
        assert all(
            st.at_version(v).robot is None or st.at_version(v).robot.timestamp >= origin  # type: ignore[union-attr]
            for v in st.versions()
        )
    finally:
        st.close()


def test_the_prediction_is_the_maps_full_frame_rendering_before_it_fused_the_frame(sqlite_url) -> None:  # type: ignore[no-untyped-def]
    """The real TSDF: the mapper's before_fuse hook (``SemanticMapper.predict_frame``, wired by
    ``run_live_mapping``) keeps, per quality view and object, exactly the colours of a full-frame raycast
    of the map taken before that frame was fused (the slow reference); the live loop publishes them as
    ``view_scores`` with a prediction older than the view's latest rendering."""
    from mapper.semantics._live import build_mapper, resolve_source

    cfg = LiveConfig(
        synthetic_size=(160, 120),
        synthetic_frames=14,
        pace=None,
        fusion_voxel=0.05,
        gaussians=False,
        semantics=SemanticsConfig(synchronous=True, rate_hz=10, quality_refresh_views=8),
        publish=PublishConfig(interval_s=0.3, clock="dataset"),
    )
    ds = resolve_source(None, cfg)
    mapper = build_mapper(ds, cfg)
    sem = SemanticMapper(GroundTruthSegmenter(ds.layout), cfg.semantics, hooks=FusionHooks(mapper.fusion))
    ref: dict[int, tuple[np.ndarray, int]] = {}

    def before_fuse(frame, T, K) -> None:  # type: ignore[no-untyped-def]
        c = mapper.fusion.raycast(mapper.K, T).color  # full frame, whole rays: the reference
        ref[frame.index] = (np.round(np.clip(c, 0, 1) * 255).astype(np.uint8), mapper.fusion.frames)
        sem.predict_frame(frame, T, K)

    mapper.before_fuse = before_fuse
    try:
        for i in range(len(ds)):
            f = ds[i]
            with sem.ingesting():
                res = mapper.ingest(f)
                assert res.pose is not None
                T = res.pose.T_world_cam
                sem.add_frame(f.index, f.timestamp, f.color, f.depth, mapper.K.matrix(), T, f.instance)
        sem.finish()
        checked = 0
        for view in sem.quality.views():
            img, gen = ref[view.index]
            assert view.predicted_generation == gen == view.index  # the map of the frames before it
            for iid, (idx, _) in view.members.items():
                np.testing.assert_array_equal(view.predicted[iid], img.reshape(-1, 3)[idx])
                checked += 1
        assert checked >= 5 and sem.predictions == sem.segmentations >= 4  # the segmented frames only
    finally:
        sem.close()
    # the live loop wires the hook and publishes the scores
    res = run_live_mapping(None, sqlite_url, threading.Event(), cfg)
    assert res.frames == 14
    st = open_store(sqlite_url)
    try:
        objs = [o for o in st.latest().active_objects if o.quality.view_scores]
        assert objs
        for o in objs:
            for s in o.quality.view_scores:
                assert s.predicted_generation is not None and s.predicted_sse is not None
                assert s.predicted_generation <= s.view < s.generation <= o.quality.generation  # type: ignore[operator]
    finally:
        st.close()


def _tsdf_semantics(frames: int) -> tuple:  # type: ignore[type-arg]
    from mapper.semantics._live import build_mapper, resolve_source

    cfg = LiveConfig(
        synthetic_size=(160, 120),
        synthetic_frames=frames,
        pace=None,
        fusion_voxel=0.05,
        gaussians=False,
        semantics=SemanticsConfig(
            synchronous=True, rate_hz=1000, quality_refresh_views=8, quality_baselines=2
        ),
        publish=PublishConfig(interval_s=0.3, clock="dataset"),
    )
    ds = resolve_source(None, cfg)
    mapper = build_mapper(ds, cfg)
    sem = SemanticMapper(GroundTruthSegmenter(ds.layout), cfg.semantics, hooks=FusionHooks(mapper.fusion))
    mapper.before_fuse = sem.predict_frame
    return cfg, ds, mapper, sem


def _ingest(mapper, sem, f) -> None:  # type: ignore[no-untyped-def]
    with sem.ingesting():
        res = mapper.ingest(f)
        assert res.pose is not None
        sem.add_frame(
            f.index, f.timestamp, f.color, f.depth, mapper.K.matrix(), res.pose.T_world_cam, f.instance
        )


def test_a_held_baseline_renders_later_views_as_the_map_was_when_it_was_held() -> None:
    """``SemanticMapper.hold_baseline``: every frame segmented while it is held carries, per object, exactly
    the colours of a full-frame raycast of the map as it was at the hold (taken then at those frames'
    poses: the reference), published as ``ViewScore.baselines`` (key, that generation, the masked error);
    frames before the hold and after ``release_baseline`` carry none. Bounded, typed errors naming the
    field. Fails without held baselines."""
    from mapper.semantics._quality import masked_sse
    from scene_model import ObjectQuality

    _, ds, mapper, sem = _tsdf_semantics(14)
    try:
        for i in range(6):
            _ingest(mapper, sem, ds[i])
        ref = {}
        for i in range(6, 10):  # the map as it is now, at the poses of the frames to come (whole rays)
            T = ds[i].T_world_cam
            ref[i] = np.round(np.clip(mapper.fusion.raycast(mapper.K, T).color, 0, 1) * 255).astype(np.uint8)
        assert sem.hold_baseline("p7") == mapper.fusion.frames == 6
        assert sem.held_baselines() == {"p7": 6}
        with pytest.raises(SemanticsInputError) as e:
            sem.hold_baseline("p7")
        assert e.value.field == "key"
        with pytest.raises(SemanticsInputError) as e:
            sem.hold_baseline("")
        assert e.value.field == "key"
        for i in range(6, 10):
            _ingest(mapper, sem, ds[i])
        assert sem.release_baseline("p7") and not sem.release_baseline("p7") and sem.held_baselines() == {}
        for i in range(10, 14):
            _ingest(mapper, sem, ds[i])
        sem.finish()
        held, differs = 0, 0
        for view in sem.quality.views():
            if not 6 <= view.index < 10:
                assert view.baselines == {}, view.index
                continue
            np.testing.assert_array_equal(view.T, ds[view.index].T_world_cam)
            gen, cols = view.baselines["p7"]
            assert gen == 6 and set(cols) == set(view.members)
            for iid, (idx, _) in view.members.items():
                np.testing.assert_array_equal(cols[iid], ref[view.index].reshape(-1, 3)[idx])
                differs += int(not np.array_equal(cols[iid], view.predicted[iid]))
                held += 1
        assert held >= 4 and differs >= 1  # not the live map's prediction (it fused frames 6.. since)
        published = 0
        for o in sem.objects():
            q: ObjectQuality = o.quality
            for s in q.view_scores:
                if not 6 <= s.view < 10:
                    assert s.baselines == ()
                    continue
                (b,) = s.baselines
                mask = np.zeros(ds[s.view].depth.size, bool)
                view = next(v for v in sem.quality.views() if v.index == s.view)
                mask[view.members[o.id][0]] = True
                want, _ = masked_sse(ref[s.view], ds[s.view].color, mask.reshape(ds[s.view].depth.shape))
                assert (b.key, b.generation) == ("p7", 6) and b.sse == pytest.approx(want, rel=1e-9)
                published += 1
        assert published >= 2
        # at most quality_baselines (2) at once
        sem.hold_baseline("a")
        sem.hold_baseline("b")
        with pytest.raises(SemanticsInputError) as e:
            sem.hold_baseline("c")
        assert e.value.field == "quality_baselines"
    finally:
        sem.close()
        mapper.stop()


def test_a_baseline_needs_a_map_that_can_freeze_and_the_prediction(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    class NoSnapshot:
        def surface_depth(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
            return None

        def render_color(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
            return None

    for cfg, field in (
        (SemanticsConfig(synchronous=True), "hooks"),
        (SemanticsConfig(synchronous=True, quality_predict=False), "quality_predict"),
    ):
        sm = SemanticMapper(GroundTruthSegmenter(sem_synthetic.layout), cfg, hooks=NoSnapshot())
        try:
            with pytest.raises(SemanticsInputError) as e:
                sm.hold_baseline("p1")
            assert e.value.field == field
        finally:
            sm.close()


class _Fed:
    """A live ``FrameStream`` the test feeds frame by frame; ``wait_taken(n)`` returns once the loop asks
    for frame ``n`` (so frames ``< n`` are fused and integrated: the loop finishes a frame first)."""

    name = "fed"

    def __init__(self, ds) -> None:  # type: ignore[no-untyped-def]
        from mapper._poses import ExternalPoses

        self.ds = ds
        # the scene's layout, so the loop segments with the ground truth (``make_segmenter``): without it
        # the loop took the learned detector where its weights were installed and ran with no semantic
        # layer (no objects, no baselines) where they were not (a checkout without ``var/models``)
        self.layout = ds.layout
        self.poses = ExternalPoses(list(ds.reference_trajectory()))
        self.cv = threading.Condition()
        self.given = 0  # frames handed to the test's feed
        self.asked = 0  # frames the loop asked for

    def start(self) -> None:
        pass

    def wait_ready(self, stop=None):  # type: ignore[no-untyped-def]
        return self.ds.intrinsics

    def external_poses(self):  # type: ignore[no-untyped-def]
        return self.poses

    def feed(self, upto: int) -> None:
        with self.cv:
            self.given = upto
            self.cv.notify_all()

    def wait_taken(self, n: int) -> None:
        with self.cv:
            assert self.cv.wait_for(lambda: self.asked > n, 60.0), (self.asked, n)

    def frames(self, stop=None):  # type: ignore[no-untyped-def]
        i = 0
        while i < len(self.ds):
            with self.cv:
                self.asked = i + 1
                self.cv.notify_all()
                self.cv.wait_for(lambda i=i: self.given > i or (stop is not None and stop.is_set()), 60.0)
                if self.given <= i:
                    return
            yield self.ds[i]
            i += 1
        with self.cv:
            self.asked = i + 1
            self.cv.notify_all()

    def close(self) -> None:
        pass


def _mission_body(pid: str, mid: str, kind: str, target: int) -> dict:  # type: ignore[type-arg]
    """The tools' MissionInfo JSON, the fields the mapper reads (tests/tools/test_reinspect.py reads the
    tools' own)."""
    wp = {"pose": {"x": 1.0, "y": 1.0, "yaw": 0.0}, "target": {"resolved_id": target}}
    return {"mission_id": mid, "proposal_id": pid, "mission": kind, "waypoints": [wp]}


def test_the_live_loop_holds_a_baseline_while_a_reinspect_mission_runs_in_the_store(sqlite_url) -> None:  # type: ignore[no-untyped-def]
    """The tools' side in another connection (as ``cogreal serve`` beside ``cogreal map ros2``): a
    reinspect mission recorded in the store's agent tables makes the live loop hold a baseline of its map
    before the next frame (keyed by the mission's proposal id, at the frames fused so far), published with
    every view taken while it runs; one that started and ended between two frames gets one too (its last
    frames are still to be fused); a patrol, another scene's mission and one that had ended before the
    loop started do not; once a mission ended (and ``linger_s`` passed) its baseline is released. Fails
    without the watch."""
    from mapper.semantics._live import resolve_source
    from scene_model import AgentStateStore, MissionWrite

    cfg = LiveConfig(
        synthetic_size=(160, 120),
        synthetic_frames=14,
        pace=None,
        fusion_voxel=0.05,
        gaussians=False,
        semantics=SemanticsConfig(synchronous=True, rate_hz=1000, quality_refresh_views=8),
        publish=PublishConfig(interval_s=0.2),
        baselines={"poll_s": 0.001, "linger_s": 0.0},
    )
    open_store(sqlite_url).close()  # the schema first (two first opens of a file race)
    tools = AgentStateStore(sqlite_url)  # the tool server's connection
    pids: dict[str, str] = {}

    def mission(mid: str, state: str, t: float, scene: str = "default", kind: str = "reinspect") -> str:
        if mid not in pids:
            rec, _ = tools.create_proposal(
                scene_id=scene, session_id=mid, scene_version=1, created_at=t, expires_at=1e12,
                message="", body={},
            )  # fmt: skip
            pids[mid] = rec.proposal_id
        pid = pids[mid]
        body = _mission_body(pid, mid, kind, 3)
        tools.record_mission(MissionWrite(pid, mid, "robot", "sim", "w", state, None, body), t)
        return pid

    mission("m-old", "arrived", 1.0)  # ended before the mapper started: not its business
    fed = _Fed(resolve_source(None, cfg))
    handle = start_live_mapping(fed, sqlite_url, cfg)
    try:
        fed.feed(4)
        fed.wait_taken(4)  # frames 0..3 mapped
        mission("m0", "running", 2.0, scene="other-scene")
        mission("m1", "running", 2.0, kind="patrol")
        p2 = mission("m2", "accepted", 2.0)
        fed.feed(8)
        fed.wait_taken(8)  # frames 4..7 mapped with m2's baseline held
        mission("m2", "arrived", 3.0)
        p3 = mission("m3", "accepted", 3.0)  # a short one: started and ended before the next frame
        mission("m3", "arrived", 3.1)
        fed.feed(14)
        res = handle.join(120)
    finally:
        fed.feed(14)
        handle.stop()
        tools.close()
    assert res is not None and res.frames == 14
    assert res.baselines_held == {p2: 4, p3: 8} and res.baseline_renders >= 5 and res.baseline_errors == 0
    st = open_store(sqlite_url)
    try:
        seen = 0
        for o in st.latest().active_objects:
            for s in o.quality.view_scores:
                got = sorted((b.key, b.generation) for b in s.baselines)
                if 4 <= s.view < 8:
                    assert got == [(p2, 4)], s.view
                    seen += 1
                elif s.view == 8:  # m2 ended at this frame's poll (lingers until the next), m3 seen ended
                    assert got == sorted([(p2, 4), (p3, 8)])
                    seen += 1
                else:  # before the missions / released (linger 0: at the next frame's poll)
                    assert got == [], s.view
        assert seen >= 2
    finally:
        st.close()
