"""The mapper's ingest frame rate with and without the semantic layer, measured so that machine load
does not decide the comparison.

Each *pass* maps the same pre-rendered frames (the dataset's renderer is not timed) through a fresh
``mapper.Mapper`` (pose source, TSDF fusion; Gaussians off unless asked: their optimiser thread would
take the cores both passes need) and, in a semantic pass, a ``SemanticMapper`` in its live
configuration: segmentation at ``rate_hz`` on the *wall* clock in the runner's thread, integration
(association, Label Splats, quality, the raycast they share) in its own thread, so the ingest thread
only offers frames. fps = frames / the time spent in ``Mapper.ingest`` + ``SemanticMapper.add_frame``
(the mapper's capacity); paced passes also count *late* frames (work not done when the next frame
arrived: the mapper fell behind the camera) and the sustained rate (frames / wall time).

One unrecorded warm-up pass with semantics comes first (the first pass of a process pays for loading
compiled kernels and first calls: ~2x slower, which would bias whichever pass came first). Passes then
alternate (without, with, with, without, ...) ``repeats`` times; the result keeps every pass, so the
spread is visible, the paired ratio of each repeat (with / without, run back to back), and a bootstrap
95% interval of the mean paired ratio: the drop is *measurable* when the whole interval lies below 1.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ._semantic_mapper import SemanticMapper, SemanticsConfig


class IngestPass(BaseModel):
    model_config = ConfigDict(frozen=True)

    semantics: bool
    fps: float
    frames: int
    ingest_s: float
    wall_s: float
    requests: int = 0
    dropped: int = 0
    completed: int = 0
    integrate_ms: float = Field(
        default=0.0, description="mean semantic integration per segmentation (its thread)"
    )
    overlapped: int = Field(default=0, description="frames whose ingest began while a semantic stage ran")
    frame_ms_median: float = Field(default=0.0, description="median per-frame time on the ingest thread")
    frame_ms_p90: float = 0.0
    frame_ms_overlapped: float = Field(
        default=0.0, description="median frame time of the ingests that began while a semantic stage ran"
    )
    frame_ms_clear: float = Field(default=0.0, description="median frame time of the other ingests")
    cpu_ms: float = Field(default=0.0, description="mean CPU time of the ingest thread per frame")
    late: int = Field(default=0, description="paced: frames whose work ended after the next frame arrived")
    sustained_fps: float = Field(
        default=0.0, description="frames / wall time (paced: the camera's rate if kept)"
    )
    load_avg_1min: float


class IngestFps(BaseModel):
    model_config = ConfigDict(frozen=True)

    passes: list[IngestPass]
    fps: float = Field(description="median over the semantic passes")
    fps_no_semantics: float = Field(description="median over the passes without")
    ratio: float = Field(description="median of the paired per-repeat ratios (with / without)")
    ratio_min: float
    ratio_max: float
    ratio_ci95: tuple[float, float] = Field(description="bootstrap 95% interval of the mean paired ratio")
    frame_ms_ratio: float = Field(
        description="median paired ratio of the median frame times (with / without)"
    )
    cpu_ratio: float = Field(description="median paired ratio of the ingest thread's CPU time per frame")
    frame_ms_overlapped: float = Field(
        description="semantic passes: median of the passes' median time of ingests overlapping a stage"
    )
    frame_ms_clear: float = Field(description="semantic passes: the same for the other ingests")
    frame_ms_no_semantics: float = Field(description="median of the passes' median frame time without")
    late: int = Field(description="late frames over the semantic passes (paced)")
    late_no_semantics: int
    sustained_fps: float = Field(description="median frames / wall time over the semantic passes")
    sustained_fps_no_semantics: float
    rate_hz: float
    pace: float | None


def _load() -> float:
    try:
        import os

        return float(os.getloadavg()[0])
    except OSError:
        return float("nan")


class _Frames:
    """The pre-rendered frames as the dataset ``build_mapper`` reads (intrinsics, layout, poses)."""

    def __init__(self, dataset: Any, frames: list[Any]) -> None:
        self.intrinsics = dataset.intrinsics
        self._frames = frames
        if hasattr(dataset, "layout"):
            self.layout = dataset.layout

    def reference_trajectory(self) -> list[Any] | None:
        from mapper.datasets import PoseSample

        ref = [
            PoseSample(timestamp=f.timestamp, T=f.T_world_cam)
            for f in self._frames
            if f.T_world_cam is not None
        ]
        return ref or None


def late_frames(ends_s: list[float], arrivals_s: list[float]) -> int:
    """Frames whose work ended (``ends_s[i]``, seconds from the start) after the next frame arrived
    (``arrivals_s[i + 1]``): the mapper fell behind the camera. The last frame has no next one."""
    return sum(int(end > nxt) for end, nxt in zip(ends_s, arrivals_s[1:], strict=False))


def _one_pass(
    frames: list[Any],
    dataset: Any,
    segmenter: Any | None,
    semantics: SemanticsConfig,
    fusion_voxel: float,
    gaussians: bool,
    pace: float | None,
) -> IngestPass:
    from ._live import FusionHooks, LiveConfig, build_mapper

    mapper = build_mapper(
        _Frames(dataset, frames), LiveConfig(gaussians=gaussians, fusion_voxel=fusion_voxel)
    )
    sem = (
        SemanticMapper(segmenter, semantics, hooks=FusionHooks(mapper.fusion))
        if segmenter is not None
        else None
    )
    K = mapper.K.matrix()  # the camera the mapper fuses with, built once (not per frame on the ingest thread)
    load0 = _load()
    times: list[float] = []
    overlapped: list[bool] = []  # per frame: its ingest began while a semantic stage ran
    cpu = 0.0
    ends: list[float] = []  # when each frame's work ended, seconds from the start
    t_wall = time.perf_counter()
    mapper.start()
    ts0 = frames[0].timestamp if frames else 0.0
    speed = pace if pace is not None and pace > 0 else 0.0  # 0: as fast as possible
    try:
        for f in frames:
            if speed:  # frames arrive at the dataset's rate (x pace), as a camera's would
                ahead = (f.timestamp - ts0) / speed - (time.perf_counter() - t_wall)
                if ahead > 0:
                    time.sleep(ahead)
            c0 = time.thread_time()
            t0 = time.perf_counter()
            before = sem.overlapped_ingests if sem is not None else 0
            if sem is not None:
                with sem.ingesting():  # the semantic threads start when the frame is done
                    res = mapper.ingest(f)
                    if res.pose is not None:
                        sem.add_frame(
                            f.index,
                            f.timestamp,
                            f.color,
                            f.depth,
                            K,
                            res.pose.T_world_cam,
                            f.instance,
                        )
            else:
                res = mapper.ingest(f)
            t1 = time.perf_counter()
            times.append(t1 - t0)
            overlapped.append(sem is not None and sem.overlapped_ingests > before)
            cpu += time.thread_time() - c0
            ends.append(t1 - t_wall)
        wall = time.perf_counter() - t_wall
        if sem is not None:
            sem.finish()
    finally:
        mapper.stop()
        if sem is not None:
            sem.close()
    ingest_s = float(sum(times))
    n = len(frames)
    extra: dict[str, Any] = {}
    if sem is not None:
        st = sem.stats()
        extra = {
            "requests": st.requested,
            "dropped": st.dropped,
            "completed": st.completed,
            "integrate_ms": 1000 * sem.integration_s / max(1, sem.segmentations),
            "overlapped": sem.overlapped_ingests,
        }
    return IngestPass(
        semantics=sem is not None,
        fps=n / ingest_s if ingest_s > 0 else 0.0,
        frames=n,
        ingest_s=ingest_s,
        wall_s=wall,
        frame_ms_median=1000 * float(np.median(times)) if times else 0.0,
        frame_ms_p90=1000 * float(np.percentile(times, 90)) if times else 0.0,
        frame_ms_overlapped=_median_ms([t for t, o in zip(times, overlapped, strict=True) if o]),
        frame_ms_clear=_median_ms([t for t, o in zip(times, overlapped, strict=True) if not o]),
        cpu_ms=1000 * cpu / max(1, n),
        late=late_frames(ends, [(f.timestamp - ts0) / speed for f in frames]) if speed else 0,
        sustained_fps=n / wall if wall > 0 else 0.0,
        load_avg_1min=(load0 + _load()) / 2,
        **extra,
    )


def _median_ms(seconds: list[float]) -> float:
    return 1000 * float(np.median(seconds)) if seconds else 0.0


def _bootstrap_mean_ci(values: list[float], *, draws: int = 4000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean of ``values`` (deterministic)."""
    if not values:
        return (float("nan"), float("nan"))
    v = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(draws, len(v)))].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def measure_ingest_fps(
    dataset: Any,
    segmenter: Any,
    semantics: SemanticsConfig | None = None,
    *,
    repeats: int = 3,
    frames: int | None = None,
    fusion_voxel: float = 0.03,
    gaussians: bool = False,
    pace: float | None = 1.0,
    warmup_frames: int = 40,
) -> IngestFps:
    """Alternating passes without and with semantics (live configuration, wall-clock rate).

    ``pace=1``: frames are offered at the dataset's clock (as live, so the semantic thread has the
    mapper's idle time; ``pace=2``: twice the dataset's rate); ``None``: as fast as possible (then
    semantics compete for the same cores and are mostly dropped: the mapper never idles).
    ``warmup_frames``: the unrecorded first pass (0: none)."""
    sc = (semantics or SemanticsConfig()).model_copy(
        update={"background_integration": True, "synchronous": False, "clock": "wall"}
    )
    n = len(dataset) if frames is None else min(frames, len(dataset))
    data = [dataset[i] for i in range(n)]
    if warmup_frames > 0 and data:
        _one_pass(data[:warmup_frames], dataset, segmenter, sc, fusion_voxel, gaussians, None)
    passes: list[IngestPass] = []
    ratios: list[float] = []
    frame_ratios: list[float] = []
    cpu_ratios: list[float] = []
    for r in range(max(1, repeats)):
        order = (False, True) if r % 2 == 0 else (True, False)
        got: dict[bool, IngestPass] = {}
        for with_sem in order:
            p = _one_pass(data, dataset, segmenter if with_sem else None, sc, fusion_voxel, gaussians, pace)
            got[with_sem] = p
            passes.append(p)
        a, b = got[True], got[False]
        if b.fps > 0:
            ratios.append(a.fps / b.fps)
        if b.frame_ms_median > 0:
            frame_ratios.append(a.frame_ms_median / b.frame_ms_median)
        if b.cpu_ms > 0:
            cpu_ratios.append(a.cpu_ms / b.cpu_ms)
    with_sem_passes = [p for p in passes if p.semantics]
    without = [p for p in passes if not p.semantics]
    nan = float("nan")
    return IngestFps(
        passes=passes,
        fps=statistics.median(p.fps for p in with_sem_passes),
        fps_no_semantics=statistics.median(p.fps for p in without),
        ratio=statistics.median(ratios) if ratios else nan,
        ratio_min=float(np.min(ratios)) if ratios else nan,
        ratio_max=float(np.max(ratios)) if ratios else nan,
        ratio_ci95=_bootstrap_mean_ci(ratios),
        frame_ms_ratio=statistics.median(frame_ratios) if frame_ratios else nan,
        cpu_ratio=statistics.median(cpu_ratios) if cpu_ratios else nan,
        frame_ms_overlapped=statistics.median(p.frame_ms_overlapped for p in with_sem_passes),
        frame_ms_clear=statistics.median(p.frame_ms_clear for p in with_sem_passes),
        frame_ms_no_semantics=statistics.median(p.frame_ms_median for p in without),
        late=sum(p.late for p in with_sem_passes),
        late_no_semantics=sum(p.late for p in without),
        sustained_fps=statistics.median(p.sustained_fps for p in with_sem_passes),
        sustained_fps_no_semantics=statistics.median(p.sustained_fps for p in without),
        rate_hz=sc.rate_hz,
        pace=pace,
    )
