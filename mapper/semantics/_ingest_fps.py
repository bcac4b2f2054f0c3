"""The mapper's ingest frame rate with and without the semantic layer, measured so that machine load
does not decide the comparison.

Each *pass* maps the same pre-rendered frames (the dataset's renderer is not timed) through a fresh
``mapper.Mapper`` (pose source, TSDF fusion; Gaussians off unless asked: their optimiser thread would
take the cores both passes need) and, in a semantic pass, a ``SemanticMapper`` in its live
configuration: segmentation at ``rate_hz`` on the *wall* clock in the runner's thread, integration
(association, Label Splats, quality, the raycast they share) in its own thread, so the ingest thread
only offers frames. fps = frames / the time spent in ``Mapper.ingest`` + ``SemanticMapper.add_frame``.
Passes alternate (without, with, with, without, ...) ``repeats`` times; the result keeps every pass, so
the spread is visible, and the paired ratio of each repeat (with / without, run back to back).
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
    load_avg_1min: float


class IngestFps(BaseModel):
    model_config = ConfigDict(frozen=True)

    passes: list[IngestPass]
    fps: float = Field(description="median over the semantic passes")
    fps_no_semantics: float = Field(description="median over the passes without")
    ratio: float = Field(description="median of the paired per-repeat ratios (with / without)")
    ratio_min: float
    ratio_max: float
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
    ingest_s = 0.0
    t_wall = time.perf_counter()
    mapper.start()
    ts0 = frames[0].timestamp if frames else 0.0
    try:
        for f in frames:
            if pace is not None and pace > 0:  # frames arrive at the dataset's rate, as a camera's would
                ahead = (f.timestamp - ts0) / pace - (time.perf_counter() - t_wall)
                if ahead > 0:
                    time.sleep(ahead)
            t0 = time.perf_counter()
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
            ingest_s += time.perf_counter() - t0
        wall = time.perf_counter() - t_wall
        if sem is not None:
            sem.finish()
    finally:
        mapper.stop()
        if sem is not None:
            sem.close()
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
        load_avg_1min=(load0 + _load()) / 2,
        **extra,
    )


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
) -> IngestFps:
    """Alternating passes without and with semantics (live configuration, wall-clock rate).

    ``pace=1``: frames are offered at the dataset's clock (as live, so the semantic thread has the
    mapper's idle time); ``None``: as fast as possible (then semantics compete for the same cores and
    are mostly dropped: the mapper never idles)."""
    sc = (semantics or SemanticsConfig()).model_copy(
        update={"background_integration": True, "synchronous": False, "clock": "wall"}
    )
    n = len(dataset) if frames is None else min(frames, len(dataset))
    data = [dataset[i] for i in range(n)]
    passes: list[IngestPass] = []
    ratios: list[float] = []
    for r in range(max(1, repeats)):
        order = (False, True) if r % 2 == 0 else (True, False)
        got: dict[bool, IngestPass] = {}
        for with_sem in order:
            p = _one_pass(data, dataset, segmenter if with_sem else None, sc, fusion_voxel, gaussians, pace)
            got[with_sem] = p
            passes.append(p)
        if got[False].fps > 0:
            ratios.append(got[True].fps / got[False].fps)
    with_fps = [p.fps for p in passes if p.semantics]
    without = [p.fps for p in passes if not p.semantics]
    return IngestFps(
        passes=passes,
        fps=statistics.median(with_fps),
        fps_no_semantics=statistics.median(without),
        ratio=statistics.median(ratios) if ratios else float("nan"),
        ratio_min=float(np.min(ratios)) if ratios else float("nan"),
        ratio_max=float(np.max(ratios)) if ratios else float("nan"),
        rate_hz=sc.rate_hz,
        pace=pace,
    )
