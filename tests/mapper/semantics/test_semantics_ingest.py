"""Nothing semantic runs on the ingest thread in background mode; the ingest-fps measurement's shape
(its numbers are measured by bench/semantics.py, not asserted here)."""

from __future__ import annotations

import threading
import time

import numpy as np

from mapper.semantics import GroundTruthSegmenter, SemanticMapper, SemanticsConfig


class _RecordingHooks:
    """Map hooks that record which thread asked (a flat grey surface 2 m away)."""

    def __init__(self) -> None:
        self.threads: list[str] = []

    def surface_depth(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        self.threads.append(threading.current_thread().name)
        return np.full((height, width), 2.0, np.float32)

    def render_color(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        self.threads.append(threading.current_thread().name)
        return np.full((height, width, 3), 128, np.uint8)


def test_background_mode_keeps_semantic_work_off_the_ingest_thread(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    hooks = _RecordingHooks()
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout),
        SemanticsConfig(rate_hz=5, background_integration=True),
        hooks=hooks,
    )
    ingest_ends: list[int] = []
    try:
        for f in ds:
            with sm.ingesting():  # the mapper's ingest of the frame
                threading.Event().wait(0.005)
            ingest_ends.append(f.index)
            sm.add(f)
            threading.Event().wait(0.01)
        during = list(hooks.threads)
        sm.finish()  # integrates the last result, re-renders the stale views (the caller's thread: ingest is over)
        st = sm.stats()
        assert sm.segmentations == st.completed > 0
        assert st.requested + st.dropped >= 8  # 40 frames at 10 fps, due at 5 Hz
    finally:
        sm.close()
    # the surface (Label Splats) and the renderings (quality) were all taken in the integration thread
    assert during and set(during) == {"semantic-integration"}
    # the surface per segmentation, and the renderings that keep per-object quality current
    assert len(hooks.threads) == sm.segmentations + sm.quality.renders
    assert len(sm.splats) > 0 and any(o.quality.views > 0 for o in sm.objects())


def test_foreground_mode_renders_after_the_view_is_fused(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    hooks = _RecordingHooks()
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=5, synchronous=True), hooks=hooks
    )
    try:
        for f in list(ds)[:6]:
            n_render = len(hooks.threads)
            sm.add(f, process=False)  # nothing rendered before the frame is fused
            assert len(hooks.threads) == n_render
            renders = sm.quality.renders
            sm.process_ready()  # the surface (Label Splats), then the stale views rendered (quality)
            assert len(hooks.threads) - n_render in (0, 1 + sm.quality.renders - renders)
    finally:
        sm.close()
    assert set(hooks.threads) == {threading.current_thread().name} and sm.segmentations >= 2


def test_ingest_fps_measurement_alternates_and_counts(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    from mapper.semantics._ingest_fps import measure_ingest_fps

    ds = sem_synthetic
    r = measure_ingest_fps(
        ds, GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=2.0), repeats=2, frames=12, pace=None
    )
    assert [p.semantics for p in r.passes] == [False, True, True, False]
    assert all(p.frames == 12 and p.fps > 0 for p in r.passes)
    sem = [p for p in r.passes if p.semantics]
    assert all(p.requests >= 1 and p.completed + p.dropped >= p.requests - 1 for p in sem)
    assert r.ratio_min <= r.ratio <= r.ratio_max
    lo, hi = r.ratio_ci95
    assert r.ratio_min <= lo <= hi <= r.ratio_max
    assert all(
        p.frame_ms_median > 0 and p.cpu_ms > 0 and p.late == 0 for p in r.passes
    )  # unpaced: never late
    assert r.frame_ms_ratio > 0 and r.cpu_ratio > 0
    # frame times split by whether a semantic stage was running when the ingest began (none without)
    assert all(p.frame_ms_overlapped == 0 and p.frame_ms_clear == p.frame_ms_median for p in r.passes
               if not p.semantics)  # fmt: skip
    assert all(p.frame_ms_clear > 0 for p in sem)  # the first frame has no stage before it
    assert r.frame_ms_no_semantics > 0 and r.frame_ms_clear > 0


def test_a_frame_is_late_when_its_work_ends_after_the_next_one_arrives() -> None:
    # how late a real mapper runs is a measurement (bench/semantics.py reports it); the rule is not
    from mapper.semantics._ingest_fps import late_frames

    arrivals = [0.0, 0.1, 0.2, 0.3]
    assert late_frames([0.05, 0.15, 0.25, 0.9], arrivals) == 0  # the last frame has no next one
    assert late_frames([0.15, 0.15, 0.35, 0.4], arrivals) == 2  # frames 0 and 2
    assert late_frames([0.1, 0.2, 0.3], arrivals[:3]) == 0  # done exactly on arrival is on time
    assert late_frames([], []) == 0


def test_bootstrap_interval_of_the_mean() -> None:
    from mapper.semantics._ingest_fps import _bootstrap_mean_ci

    assert _bootstrap_mean_ci([0.97] * 5) == (0.97, 0.97)
    lo, hi = _bootstrap_mean_ci([0.9, 1.0, 1.1, 0.95, 1.05, 1.0])
    assert lo < 1.0 < hi and hi - lo < 0.2
    lo, hi = _bootstrap_mean_ci([0.95, 0.96, 0.94, 0.95, 0.97, 0.95])
    assert hi < 1.0  # a consistent 5% drop is measurable


class _ShiftedSurface(_RecordingHooks):
    """The map's surface agrees with the sensor on the right half of the image, 1 m behind it on the left
    (a silhouette whose surface ray hits the wall behind the object)."""

    def __init__(self, depth: np.ndarray) -> None:
        super().__init__()
        self.depth = depth

    def surface_depth(self, T_world_cam, K, width, height, prior=None):  # type: ignore[no-untyped-def]
        d = self.depth.copy()
        d[:, : width // 2] += 1.0
        return d


def test_label_splats_only_where_surface_and_sensor_agree(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    f0 = ds[0]
    K = f0.intrinsics.matrix()
    Tcw = np.linalg.inv(f0.T_world_cam)

    def splat_columns(agreement: tuple[float, float]) -> np.ndarray:
        cfg = SemanticsConfig(rate_hz=10, synchronous=True, surface_agreement=agreement)
        sm = SemanticMapper(GroundTruthSegmenter(ds.layout), cfg, hooks=_ShiftedSurface(f0.depth))
        try:
            for i in (0, 1):  # the same image from a camera turned 6 degrees: an independent second view
                T = f0.T_world_cam.copy()
                if i:
                    c, s = np.cos(np.radians(6)), np.sin(np.radians(6))
                    T[:3, :3] = T[:3, :3] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
                sm.add_frame(i, 0.1 * i, f0.color, f0.depth, K, T, f0.instance)
            pc = sm.splats.positions @ Tcw[:3, :3].T + Tcw[:3, 3]
            return np.asarray(K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2])
        finally:
            sm.close()

    half = f0.intrinsics.width // 2
    u = splat_columns(SemanticsConfig().surface_agreement)
    assert len(u) > 20 and u.min() >= half - 3  # none from the half where the surface is elsewhere
    lax = splat_columns((10.0, 0.0))  # no agreement test: splats on the wrong surface too
    assert lax.min() < half - 10


def test_add_frame_does_not_wait_for_the_semantic_lock(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=10, background_integration=True)
    )
    held, release = threading.Event(), threading.Event()

    def stage() -> None:  # what an integration stage does: hold the semantic state's lock
        with sm.lock:
            held.set()
            release.wait(30)

    t = threading.Thread(target=stage)
    t.start()
    held.wait(10)
    sent: list[bool] = []
    ingest = threading.Thread(target=lambda: sent.extend(sm.add(f) for f in list(ds)[:3]))
    try:
        ingest.start()
        ingest.join(10)  # a frame offered while the lock is held still returns
        assert not ingest.is_alive() and len(sent) == 3 and sent[0]
    finally:
        release.set()
        t.join(10)
        ingest.join(10)
        sm.close()


class _Watching:
    """A segmenter that records, as each request starts, whether its frame's block is still open."""

    name = "watching"

    def __init__(self, inner: GroundTruthSegmenter) -> None:
        self.inner = inner
        self.open_frames: set[int] = set()  # frames inside their ingesting() block (the test keeps it)
        self.started_inside: list[tuple[int, bool]] = []

    def segment(self, request):  # type: ignore[no-untyped-def]
        self.started_inside.append((request.frame_index, request.frame_index in self.open_frames))
        return self.inner.segment(request)


def _segmented(sm: SemanticMapper, timeout_s: float = 30.0) -> None:
    """Wait until every request handed to the segmenter has finished (or failed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = sm.stats()
        if st.completed + st.errors >= st.requested:
            return
        threading.Event().wait(0.005)
    raise AssertionError(f"segmenter still busy after {timeout_s} s: {sm.stats()}")


def test_requests_made_inside_ingesting_start_after_the_frame(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    seg = _Watching(GroundTruthSegmenter(ds.layout))
    sm = SemanticMapper(seg, SemanticsConfig(rate_hz=5, background_integration=True))
    try:
        for f in list(ds)[:12]:
            with sm.ingesting():
                seg.open_frames.add(f.index)
                sm.add(f)
                threading.Event().wait(0.01)  # the rest of the mapper's frame (gives a woken worker time)
                seg.open_frames.discard(f.index)  # the frame is done; the block exits right after
            _segmented(sm)  # this frame's request (if due) done before the next frame
        sm.finish()
    finally:
        sm.close()
    assert len(seg.started_inside) >= 3 and sm.segmentations == len(seg.started_inside)
    # no request started while the block it was made in was open: it is handed over at the exit
    assert [inside for _i, inside in seg.started_inside] == [False] * len(seg.started_inside)


def test_add_frame_refuses_bad_colour_on_every_frame(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    import pytest

    from mapper.semantics import SemanticsInputError

    ds = sem_synthetic
    f = ds[0]
    sm = SemanticMapper(GroundTruthSegmenter(ds.layout), SemanticsConfig(rate_hz=0.1))
    try:
        assert sm.add(f)  # due: sent
        grey = f.color[..., 0]
        with pytest.raises(SemanticsInputError) as e:  # not due, still checked
            sm.add_frame(1, f.timestamp + 0.1, grey, f.depth, f.intrinsics.matrix(), f.T_world_cam)
        assert e.value.field == "color"
        with pytest.raises(SemanticsInputError) as e:
            sm.add_frame(-1, f.timestamp + 0.2, f.color, f.depth, f.intrinsics.matrix(), f.T_world_cam)
        assert sm.frames == 1
    finally:
        sm.close()
