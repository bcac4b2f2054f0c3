"""The semantic layer beside the geometric mapper: segmentation at a fixed rate, 3D instances,
Label Splats and per-object quality, reduced to ``ObjectState`` records for the publisher.

The geometric mapper calls ``add_frame(...)`` once per frame (never blocked: segmentation runs in
the ``SegmenterRunner`` thread) and the semantic results are integrated when they arrive. Two
optional hooks connect the TSDF/Gaussian map: ``surface_depth`` (the TSDF raycast depth at a pose,
so Label Splats land on the SDF surface) and ``render_color`` (the map's rendering at a pose, for
per-object PSNR).
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import OrderedDict
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from scene_model import AABB, OBB, LabelCandidate, ObjectQuality, ObjectStatus

from .._threads import background_priority, shorter_gil_slices
from ._auditor import AuditorLoops, AuditRequest
from ._colors import ColorSampler
from ._completion import CompletionConfig, complete_surfaces
from ._errors import SemanticsInputError
from ._geometry import aabb, centroid, obb_pca, object_box, surface_coverage
from ._instances import Assignment, InstanceConfig, InstanceMap, _erode
from ._label_splats import LabelSplatConfig, LabelSplats
from ._lift import backproject, key_centers
from ._quality import QualityTracker
from ._runner import Clock, RunnerStats, SegmenterRunner
from ._segmenter import Detection, Segmentation, Segmenter, SegmentInput

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
I32 = npt.NDArray[np.int32]
I64 = npt.NDArray[np.int64]


class SemanticsConfig(BaseModel):
    """Everything the semantic layer reads; presets are plain instances of this."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rate_hz: float = Field(default=2.0, gt=0, description="segmentation requests per second")
    clock: Clock = Field(default="dataset", description="which clock rate_hz counts in")
    synchronous: bool = Field(
        default=False, description="wait for each due segmentation (evaluation only: blocks the mapper)"
    )
    instances: InstanceConfig = InstanceConfig()
    label_splats: LabelSplatConfig = LabelSplatConfig()
    completion: CompletionConfig = Field(
        default_factory=CompletionConfig,
        description="at finish(): the fused surface no segmented view labelled, given to the object whose box "
        "holds it and whose Label Splats are nearest (the hooks' surface_points())",
    )
    splat_stride: int = Field(default=1, ge=1, description="pixel stride for Label Splat candidates")
    surface_agreement: tuple[float, float] = Field(
        default=(0.03, 0.02),
        description="a semantic pixel becomes a Label Splat candidate only where the TSDF surface depth "
        "and the sensor depth agree within a + b * depth metres (a mask pixel on a silhouette whose "
        "surface ray hits the background would label the wall behind the object)",
    )
    raycast_window: float | None = Field(
        default=0.3,
        gt=0,
        description="the map's raycast for a segmented view (surface for Label Splats, rendering for quality) "
        "searches each pixel's surface within +- this many metres of its sensor depth (pixels without depth "
        "march the whole range): ~10x less work than marching every ray from depth_min in a 5 m room; None "
        "marches every ray fully",
    )
    quality_window: int = Field(
        default=8,
        ge=1,
        description="per-object PSNR pools up to this many viewpoint-diverse segmented views of the object "
        "(its newest among them)",
    )
    quality_min_pixels: int = Field(
        default=20, ge=1, description="an object's mask in a view with fewer pixels is left out of its PSNR"
    )
    quality_refresh_views: int = Field(
        default=2,
        ge=0,
        description="after each integrated segmentation, render this many of the views whose rendering is "
        "older than the map (the new view and the other views of the objects it saw first, then the least "
        "recently rendered), so per-object PSNR is "
        "the current map's; finish() and refresh_quality() render every stale one",
    )
    quality_raycast_window: float | None = Field(
        default=None,
        gt=0,
        description="the quality rendering searches each mask pixel's surface within this many metres of "
        "its sensor depth; None marches the whole ray, as a full rendering does (a window renders the pixels "
        "of a thin object the map missed black instead of the surface behind it: measured, that broke the "
        "agreement with an offline evaluation, rho 0.49 instead of 0.98)",
    )
    quality_predict: bool = Field(
        default=True,
        description="render each frame due for segmentation at its pose before the geometric mapper fuses "
        "it (``predict_frame``, the mapper's before_fuse hook; the quality rendering's renderer and prior "
        "window, the whole frame) and publish that novel-view prediction's error beside the view's score "
        "(ObjectQuality.view_scores): one raycast per segmented frame on the ingest thread. Not with "
        "background_integration (the ingest thread would wait for the integration thread's raycast)",
    )
    quality_baselines: int = Field(
        default=4,
        ge=0,
        le=8,
        description="baselines (frozen copies of the map, ``hold_baseline``) that may be held at once; while "
        "one is held every frame ``predict_frame`` renders is also rendered by it, and the view's score "
        "carries that rendering's error (``ViewScore.baselines``): one more raycast per segmented frame each",
    )
    centroid: Literal["fit", "box", "mean"] = Field(
        default="fit",
        description="object box and centroid: fit (box, upright cylinder or sphere, whichever the points fit "
        "best; minimum-area footprint yaw), box (PCA yaw box), or box with the mean of its points",
    )
    min_points: int = Field(
        default=10, ge=1, description="objects with fewer semantic points are not published"
    )
    buffer_frames: int = Field(default=8, ge=1, description="frames kept until their segmentation returns")
    background_integration: bool = Field(
        default=False,
        description="integrate finished segmentations in a thread of their own (live mapping) instead "
        "of in process_ready() on the mapper's thread; the map's rendering for per-object PSNR is then "
        "taken there too, after the view was fused (nothing semantic runs on the ingest thread)",
    )
    gil_switch_interval_s: float | None = Field(
        default=0.0005,
        gt=0,
        description="with background integration: the interpreter's GIL switch interval is lowered to this "
        "(process-wide; Python's default 5 ms lets a busy semantic thread hold up each of the ingest thread's "
        "GIL re-acquisitions); None leaves it alone",
    )
    yield_max_s: float = Field(
        default=1.0,
        gt=0,
        description="background mode: the longest a stage waits for the mapper to leave ingesting() "
        "(a mapper that never idles still gets its semantics, late)",
    )
    max_backlog: int = Field(
        default=2,
        ge=1,
        description="segmentations waiting for integration; while this many wait, due requests are "
        "dropped (counted in stats().dropped_backlog)",
    )


class MapHooks(Protocol):
    """What the geometric mapper offers the semantic layer (both may return None)."""

    def surface_depth(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> F32 | None: ...

    def render_color(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> U8 | None: ...


class BaselineMap(Protocol):
    """A frozen map a baseline renders with (``FusionHooks.snapshot()``): its generation (frames fused when
    it was taken) and ``render_color`` like ``MapHooks.render_color``."""

    @property
    def generation(self) -> int: ...

    def render_color(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> U8 | None: ...


class VocabularyLike(Protocol):
    def classes(self) -> tuple[str, ...]: ...

    def canonical(self, label: str, timestamp: float, T_world_cam: F64 | None = None) -> str | None: ...


class _View:
    __slots__ = ("K", "T", "baselines", "color", "depth", "index", "instance", "predicted", "timestamp")

    def __init__(
        self, index: int, timestamp: float, color: U8, depth: F32, K: F64, T: F64, instance: I32 | None
    ) -> None:
        self.index, self.timestamp, self.color, self.depth = index, timestamp, color, depth
        self.K, self.T, self.instance = K, T, instance
        self.predicted: tuple[U8, int] | None = None  # the map's rendering before it fused the frame
        self.baselines: tuple[
            tuple[str, U8, int], ...
        ] = ()  # the held baselines' renderings (key, image, gen)


class ObjectState(BaseModel):
    """One active instance, reduced for publishing (geometry from Label Splats when it has them)."""

    model_config = ConfigDict(frozen=True)

    id: int
    label: str
    label_confidence: float
    candidates: tuple[LabelCandidate, ...]
    centroid: tuple[float, float, float]
    aabb: AABB
    obb: OBB
    coverage: float
    quality: ObjectQuality
    first_seen: float
    last_seen: float
    status: ObjectStatus
    points: int = Field(description="semantic points the geometry came from")
    from_label_splats: bool


class SemanticMapper:
    def __init__(
        self,
        segmenter: Segmenter,
        config: SemanticsConfig | None = None,
        *,
        hooks: MapHooks | None = None,
        vocabulary: VocabularyLike | None = None,
        auditor: AuditorLoops | None = None,
    ) -> None:
        self.config = config or SemanticsConfig()
        self.auditor = auditor
        self.hooks = hooks
        self.vocabulary = vocabulary
        self.instances = InstanceMap(self.config.instances)
        self.splats = LabelSplats(self.config.label_splats)
        self.quality = QualityTracker(self.config.quality_window, self.config.quality_min_pixels)
        # completed surface points (finish(): complete_surfaces()) and their instance ids
        self.completed_points: F64 = np.zeros((0, 3), np.float64)
        self.completed_ids: I64 = np.zeros(0, np.int64)
        self.colors = ColorSampler()  # the colour attribute's samples (mapper/semantics/_colors.py)
        if self.config.background_integration and not self.config.synchronous:
            shorter_gil_slices(self.config.gil_switch_interval_s)
        self._runner = SegmenterRunner(
            segmenter,
            rate_hz=self.config.rate_hz,
            clock=self.config.clock,
            max_results=self.config.max_backlog,
            background=not self.config.synchronous,  # synchronous: add_frame waits for each result
        )
        self._views: OrderedDict[int, _View] = OrderedDict()
        # frame index -> (pose bytes, the map's rendering before it fused the frame, that map's generation,
        # the held baselines' renderings of it)
        self._predictions: OrderedDict[int, tuple[bytes, U8, int, tuple[tuple[str, U8, int], ...]]] = (
            OrderedDict()
        )
        self.predictions = 0  # predictions rendered (predict_frame)
        self.prediction_s = 0.0  # time spent rendering them (the ingest thread's)
        self._baselines: OrderedDict[str, BaselineMap] = OrderedDict()  # held baselines, oldest first
        self._baselines_lock = threading.Lock()
        self.baseline_renders = 0  # frames rendered by a held baseline (predict_frame)
        self.baseline_s = 0.0  # time spent on them and on taking the copies
        self._views_lock = threading.Lock()  # the views buffer only (add_frame never waits on a stage)
        self._merges_seen = 0
        self._splat_groups: tuple[tuple[int, int], dict[int, F64]] | None = None
        self._boxes: dict[int, tuple[bytes, OBB]] = {}  # instance -> (points digest, its object_box)
        self.frames = 0
        self.segmentations = 0
        self.segmented_frames: list[int] = []  # frame index of every integrated segmentation (evaluation)
        # with ground-truth instance images: per ground-truth id (instance value - 1), segmented views in
        # which it has pixels, and those pixels (the evaluation's per-object table)
        self.gt_views: dict[int, list[int]] = {}
        self.unmatched_pixels = 0  # semantic pixels whose detection went to no instance
        self.integration_s = 0.0  # time spent integrating segmentations (whichever thread)
        self.lock = threading.RLock()  # guards the instance / splat / quality state
        self._closing = threading.Event()
        self._ingest_cv = threading.Condition()  # ingesting(): frames ingested so far
        self._ingests = 0
        self._finishing = False
        self._stage_running = False
        self._in_ingest = False  # inside ingesting(): add_frame defers waking the segmenter to its exit
        self._ingest_thread: int | None = None
        self._wake_runner = False
        self.overlapped_ingests = 0  # ingests that began while a semantic stage was still running
        self._process_lock = threading.Lock()
        self._integrator: threading.Thread | None = None
        if hooks is not None and hasattr(hooks, "idle"):
            # the map's raycast for a stage pauses while the mapper ingests (busy / wait_idle)
            setattr(hooks, "idle", self)  # noqa: B010 -- not part of the MapHooks protocol
        if self.config.background_integration and not self.config.synchronous:
            self._integrator = threading.Thread(
                target=self._integrate_loop, name="semantic-integration", daemon=True
            )
            self._integrator.start()

    # -- ingest ---------------------------------------------------------------------------
    def predicts(self) -> bool:
        """Whether ``predict_frame`` renders (``quality_predict``, map hooks, not background mode)."""
        return (
            self.config.quality_predict
            and self.hooks is not None
            and (self.config.synchronous or not self.config.background_integration)
        )

    def predict_frame(self, frame: object, T_world_cam: F64, K: F64) -> bool:
        """The geometric mapper's hook before it fuses ``frame`` (a ``mapper.datasets.Frame``, duck-typed)
        at pose ``T_world_cam``, intrinsics ``K`` [3, 3]: when the frame is due for segmentation, the map's
        rendering of that pose (the quality refresh's renderer and prior window over the whole frame) is
        kept until ``add_frame`` of the same frame at the same pose, whose quality view then carries this
        novel-view prediction. Returns True when it rendered."""
        hooks = self.hooks
        if hooks is None or not self.predicts():
            return False
        index, timestamp = int(frame.index), float(frame.timestamp)  # type: ignore[attr-defined]
        depth = np.asarray(frame.depth)  # type: ignore[attr-defined]
        if depth.ndim != 2:
            raise SemanticsInputError("depth", f"must be [H, W], got {depth.shape}")
        if not self._runner.is_due(timestamp):
            return False
        T = np.asarray(T_world_cam, np.float64)
        h, w = depth.shape
        win = self.config.quality_raycast_window
        # every pixel (the masks are not known yet): whole rays, as QualityView.prior(None) marks the
        # members' pixels, or near the sensor depth
        prior = None if win is None else (np.asarray(depth, np.float32), win)
        t0 = time.perf_counter()
        gen = self.map_generation()
        Km = np.asarray(K, np.float64)
        rendered = hooks.render_color(T, Km, w, h, prior)
        self.prediction_s += time.perf_counter() - t0
        self.predictions += 1
        if rendered is None:
            return False
        with self._baselines_lock:
            held = list(self._baselines.items())
        base: list[tuple[str, U8, int]] = []
        t1 = time.perf_counter()
        for key, b in held:  # the same view, rendered by each map held since before it
            img = b.render_color(T, Km, w, h, prior)
            if img is not None:
                base.append((key, np.asarray(img, np.uint8), int(b.generation)))
                self.baseline_renders += 1
        self.baseline_s += time.perf_counter() - t1
        with self._views_lock:
            self._predictions[index] = (T.tobytes(), np.asarray(rendered, np.uint8), gen, tuple(base))
            while len(self._predictions) > self.config.buffer_frames:
                self._predictions.popitem(last=False)
        return True

    # -- baselines -------------------------------------------------------------------------
    def hold_baseline(self, key: str) -> int:
        """Freeze the map as it is now under ``key`` (e.g. a reinspect mission's id: the map as it was when
        the mission started) and, until ``release_baseline(key)``, render every frame ``predict_frame``
        renders with it too: the frame's quality view then carries that rendering's error per object
        (``ViewScore.baselines``), so a reader can compare a view taken later with how the map *before*
        rendered it. Returns the baseline's generation (frames the map had fused). At most
        ``quality_baselines`` at once; needs the map hooks' ``snapshot()`` and the prediction
        (``predicts()``)."""
        if not isinstance(key, str) or not 1 <= len(key) <= 200:
            raise SemanticsInputError("key", f"must be a string of 1 to 200 characters, got {key!r}")
        if not self.predicts():
            raise SemanticsInputError(
                "quality_predict",
                "a baseline renders with the prediction: on, with map hooks, not background mode",
            )
        snap = getattr(self.hooks, "snapshot", None)
        if not callable(snap):
            raise SemanticsInputError("hooks", "the map hooks cannot freeze the map (no snapshot())")
        limit = self.config.quality_baselines
        with self._baselines_lock:
            if key in self._baselines:
                raise SemanticsInputError("key", f"baseline {key!r} is already held")
            if len(self._baselines) >= limit:
                raise SemanticsInputError(
                    "quality_baselines",
                    f"at most {limit} baselines held at once ({', '.join(self._baselines) or 'none'} held); "
                    "release one first",
                )
            t0 = time.perf_counter()
            frozen: BaselineMap = snap()  # under the lock: two callers cannot both take the last place
            self.baseline_s += time.perf_counter() - t0
            self._baselines[key] = frozen
        return int(frozen.generation)

    def release_baseline(self, key: str) -> bool:
        """Stop rendering with baseline ``key`` and drop its copy; False when none is held under it (the
        scores already published keep it)."""
        with self._baselines_lock:
            return self._baselines.pop(key, None) is not None

    def held_baselines(self) -> dict[str, int]:
        """The held baselines' keys (oldest first) and generations."""
        with self._baselines_lock:
            return {k: int(b.generation) for k, b in self._baselines.items()}

    def add_frame(
        self,
        index: int,
        timestamp: float,
        color: U8,
        depth: F32,
        K: F64,
        T_world_cam: F64,
        instance: I32 | None = None,
        *,
        process: bool = True,
    ) -> bool:
        """Offer one frame; returns True when it was sent for segmentation. Never waits (unless
        ``config.synchronous``).

        ``process=False`` defers integrating finished segmentations to ``process_ready()`` (call it after
        the geometric mapper fused the frame, so Label Splats and per-object quality see this frame's
        surface)."""
        if index < 0:
            raise SemanticsInputError("index", f"must be >= 0, got {index}")
        if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
            raise SemanticsInputError("color", f"must be [H, W, 3] uint8, got {color.shape} {color.dtype}")
        if depth.shape != color.shape[:2]:
            raise SemanticsInputError("depth", f"shape {depth.shape} differs from colour {color.shape[:2]}")
        self.frames += 1
        if self._runner.skip_if_not_due(timestamp):  # most frames: one lock, nothing built
            if process and self._integrator is None:
                self.process_ready()
            return False
        vocabulary = self.vocabulary

        def request() -> SegmentInput:  # built (and validated) in the segmenter's thread
            return SegmentInput(
                frame_index=index,
                timestamp=timestamp,
                color=color,
                instance=instance,
                vocabulary=vocabulary.classes() if vocabulary is not None else (),
                depth=depth,
            )

        # due (offer_lazy checks again under its lock): the view is stored before the request goes out,
        # as its result can come back at once
        view = _View(
            index,
            timestamp,
            color,
            depth,
            np.asarray(K, np.float64),
            np.asarray(T_world_cam, np.float64),
            instance,
        )
        with self._views_lock:  # not self.lock: a semantic stage may hold that for ~100 ms
            pred = self._predictions.pop(index, None)
            if pred is not None and pred[0] == view.T.tobytes() and pred[1].shape == color.shape:
                view.predicted = (pred[1], pred[2])  # rendered at this pose before the map fused it
                view.baselines = pred[3]
            self._views[index] = view
            while len(self._views) > self.config.buffer_frames:
                self._views.popitem(last=False)
        # inside ingesting() the worker is woken when the frame is done (at its exit), not now
        defer = self._in_ingest and not self.config.synchronous
        sent = self._runner.offer_lazy(timestamp, request, wake=not defer)
        if sent and defer:
            self._wake_runner = True
        if not sent:
            with self._views_lock:
                self._views.pop(index, None)
        elif self.config.synchronous:
            self._runner.wait_idle(60.0)
        if process and self._integrator is None:
            self.process_ready()
        return sent

    def add(self, frame: object, *, process: bool = True) -> bool:
        """``add_frame`` for a ``mapper.datasets.Frame`` (duck-typed: needs a pose)."""
        T = getattr(frame, "T_world_cam", None)
        if T is None:
            raise SemanticsInputError("T_world_cam", "the semantic layer needs a posed frame")
        return self.add_frame(
            frame.index,  # type: ignore[attr-defined]
            frame.timestamp,  # type: ignore[attr-defined]
            frame.color,  # type: ignore[attr-defined]
            frame.depth,  # type: ignore[attr-defined]
            frame.intrinsics.matrix(),  # type: ignore[attr-defined]
            T,
            getattr(frame, "instance", None),
            process=process,
        )

    def process_ready(self) -> int:
        """Integrate every finished segmentation (the caller's thread); returns how many.

        The map's raycast for the view (surface depth + rendering) is taken outside ``self.lock``; in
        background mode each stage first waits while the mapper is inside ``ingesting()``."""
        n = 0
        with self._process_lock:  # one integrating caller at a time (finish() waits for the thread)
            n = self._process_ready()
        return n

    def _process_ready(self) -> int:
        n = 0
        for seg in self._runner.poll():
            with self._views_lock:
                view = self._views.pop(seg.frame_index, None)
            if view is None:
                continue
            # three stages, each started just after the mapper finished a frame (background mode):
            # the raycast (gives way to the mapper: TSDFFusion.raycast(idle=...)), association,
            # Label Splats + quality
            with self._stage():
                surface = self._map_views(view, seg)
            with self._stage(), self.lock:
                dets, assigns = self._associate(seg, view)
            with self._stage(), self.lock:
                self._place(dets, assigns, view, surface)
            if self.config.quality_refresh_views:
                seen = {a.instance_id for a in assigns if a.instance_id is not None}
                with self._stage():  # the views of what this frame saw first: the map changed there
                    self._refresh_quality(self.config.quality_refresh_views, prefer=seen)
            n += 1
        return n

    def map_generation(self) -> int:
        """How many frames the map has fused (the hooks' ``generation()``; else frames offered): a view's
        rendering older than this is stale."""
        g = getattr(self.hooks, "generation", None)
        return int(g()) if callable(g) else self.frames

    def refresh_quality(self, max_views: int | None = None) -> int:
        """Re-render (at most ``max_views``, all when None) the segmented views whose rendering is older
        than the current map, so every object's ``quality`` is the current map's PSNR on its recent
        views; returns how many were rendered. Safe from any thread (one integrating caller at a
        time); the reinspect mission calls it after fusing new views, before reading the qualities."""
        with self._process_lock:
            return self._refresh_quality(max_views)

    def _refresh_quality(self, max_views: int | None, prefer: Collection[int] = ()) -> int:
        hooks = self.hooks
        if hooks is None:
            return 0
        gen = self.map_generation()
        with self.lock:
            todo = self.quality.stale(gen, prefer)
        if max_views is not None:
            todo = todo[:max_views]
        for v in todo:  # the raycast runs outside the lock (it gives way to the mapper in background mode)
            rendered = hooks.render_color(
                v.T, v.K, v.width, v.height, v.prior(self.config.quality_raycast_window)
            )
            self.quality.renders += 1
            if rendered is not None:
                with self.lock:
                    v.score(rendered, gen)
        return len(todo)

    @contextmanager
    def _stage(self) -> Iterator[None]:
        """One integration stage: started just after an ingest (background mode), flagged while it runs
        (``ingesting()`` counts overlaps), its time added to ``integration_s``."""
        self._yield_to_ingest()
        t0 = time.perf_counter()
        self._stage_running = True
        try:
            yield
        finally:
            self._stage_running = False
        self.integration_s += time.perf_counter() - t0

    @contextmanager
    def ingesting(self) -> Iterator[None]:
        """Wrap the mapper's work on one frame: its ingest and then ``add_frame`` of it. In background
        mode each semantic stage starts right after the block (a stage under way finishes), and a
        segmentation request made inside it is handed to the segmenter's thread at the block's exit, so
        the semantic work fills the mapper's idle time between frames instead of competing with it (a
        background thread woken mid-frame takes the interpreter from the ingest thread at every
        switch interval: ~0.1 ms per frame, measured)."""
        if self._stage_running:
            self.overlapped_ingests += 1
        self._ingest_thread = threading.get_ident()
        self._in_ingest = True
        try:
            yield
        finally:
            self._in_ingest = False
            if self._wake_runner:
                self._wake_runner = False
                self._runner.wake()
            with self._ingest_cv:
                self._ingests += 1
                self._ingest_cv.notify_all()

    def busy(self) -> bool:
        """The mapper is inside ``ingesting()`` on another thread (a background stage should pause)."""
        return self._in_ingest and threading.get_ident() != self._ingest_thread

    def wait_idle(self, timeout_s: float) -> None:
        """Block while ``busy()`` (at most ``timeout_s``; not after ``finish()``/``close()``)."""
        if not self.busy():
            return
        with self._ingest_cv:
            self._ingest_cv.wait_for(
                lambda: not self._in_ingest or self._finishing or self._closing.is_set(), timeout_s
            )

    def _yield_to_ingest(self) -> None:
        """Background mode, once ``ingesting()`` is in use: wait for the end of the next ingest (or
        ``yield_max_s``); no wait after ``finish()``."""
        if self._integrator is None or threading.current_thread() is not self._integrator:
            return
        with self._ingest_cv:
            if self._ingests == 0 or self._finishing or self._closing.is_set():
                return
            seen = self._ingests
            self._ingest_cv.wait_for(
                lambda: self._ingests != seen or self._finishing or self._closing.is_set(),
                self.config.yield_max_s,
            )

    def _map_views(self, view: _View, seg: Segmentation | None = None) -> F32 | None:
        """The TSDF surface depth at the view for Label Splats: one raycast, of the pixels inside ``seg``'s
        masks only when given (the rest is not used) and near the sensor depth (``raycast_window``). The
        rendering for per-object quality is the refresh stage's (whole rays)."""
        if self.hooks is None:
            return None
        h, w = view.depth.shape
        win = self.config.raycast_window
        prior = None
        if win is not None:  # search near the sensor depth only
            want = np.zeros((h, w), bool)
            for d in seg.detections if seg is not None else ():
                want |= d.mask
            pd = view.depth if seg is None else np.where(want, view.depth, np.float32(-1)).astype(np.float32)
            prior = (pd, win)
        return self.hooks.surface_depth(view.T, view.K, w, h, prior)

    def _integrate_loop(self) -> None:
        background_priority()
        while not self._closing.is_set():
            if self._runner.wait_results(0.2):
                self.process_ready()

    def finish(self, timeout_s: float = 30.0) -> None:
        """Wait for the in-flight segmentation and integrate it (end of a run: no more yielding)."""
        with self._ingest_cv:
            self._finishing = True
            self._ingest_cv.notify_all()
        deadline = time.monotonic() + timeout_s
        self._runner.wait_idle(timeout_s)
        if self._integrator is not None and self._integrator.is_alive():
            # the integration thread takes the last results (poll() runs under _process_lock)
            while self._runner.waiting() and time.monotonic() < deadline:
                time.sleep(0.005)
            with self._process_lock:
                pass
        self.process_ready()
        self.refresh_quality()
        if self.config.completion.enabled:
            self.complete_surfaces()

    def complete_surfaces(self) -> int:
        """Label the map's fused surface that no segmented view labelled (``_completion``): needs the
        hooks' ``surface_points()`` (``FusionHooks``); returns how many points were completed."""
        get = getattr(self.hooks, "surface_points", None)
        if not callable(get):
            return 0
        surface = np.asarray(get(), np.float64).reshape(-1, 3)
        with self.lock:
            boxes = {o.id: o.obb for o in self._objects(True) if o.from_label_splats}
            ids = self.splats.instance_ids(self.instances.resolve)
            pts, owner = complete_surfaces(
                surface,
                self.splats.positions,
                ids,
                boxes,
                self.config.label_splats.splat_voxel,
                self.config.completion,
            )
            self.completed_points, self.completed_ids = pts, owner
        return int(pts.shape[0])

    def completed_of(self, instance_id: int) -> F64:
        """``[M, 3]`` completed surface points of one (resolved) instance."""
        if self.completed_ids.size == 0:
            return np.zeros((0, 3), np.float64)
        uniq, inv = np.unique(self.completed_ids, return_inverse=True)  # resolve each id once, not per point
        lut = np.fromiter((self.instances.resolve(int(i)) for i in uniq), np.int64, uniq.size)
        out: F64 = self.completed_points[lut[inv.reshape(-1)] == instance_id]
        return out

    def close(self) -> None:
        self._closing.set()
        with self._ingest_cv:
            self._ingest_cv.notify_all()
        self._runner.close()
        if self._integrator is not None:
            self._integrator.join(5.0)

    def stats(self) -> RunnerStats:
        return self._runner.stats()

    # -- integration ----------------------------------------------------------------------
    def _detections(self, seg: Segmentation, view: _View) -> list[Detection]:
        if self.vocabulary is None:
            return list(seg.detections)
        out = []
        for d in seg.detections:
            lab = self.vocabulary.canonical(d.label, view.timestamp, view.T)
            if lab is not None:
                out.append(d if lab == d.label else Detection(label=lab, score=d.score, mask=d.mask))
        return out

    def _associate(self, seg: Segmentation, view: _View) -> tuple[list[Detection], list[Assignment]]:
        """Masks to instances (lift, overlap, merges, splits)."""
        self.segmentations += 1
        self.segmented_frames.append(view.index)
        if view.instance is not None:
            counts = np.bincount(np.asarray(view.instance, np.int64).ravel().clip(0))
            for v in np.nonzero(counts)[0].tolist():
                if v > 0:
                    rec = self.gt_views.setdefault(v - 1, [0, 0])
                    rec[0] += 1
                    rec[1] += int(counts[v])
        if self.auditor is not None:
            self.auditor.offer(
                AuditRequest(
                    frame_index=view.index,
                    timestamp=view.timestamp,
                    color=view.color,
                    detections=seg.detections,
                    vocabulary=self.vocabulary.classes() if self.vocabulary is not None else (),
                    T_world_cam=view.T,
                    instance=view.instance,
                )
            )
        dets = self._detections(seg, view)
        assigns = self.instances.integrate(dets, view.depth, view.K, view.T, view.timestamp)
        for m in self.instances.pending_merges[self._merges_seen :]:
            self.quality.merge(m.absorbed_id, m.survivor_id)
            self.colors.merge(m.absorbed_id, m.survivor_id)
        self._merges_seen = len(self.instances.pending_merges)
        return dets, assigns

    def _place(
        self, dets: list[Detection], assigns: list[Assignment], view: _View, surface: F32 | None
    ) -> None:
        """Label Splat candidates on the surface depth; the view's masks recorded for per-object quality
        (rendered by the next refresh: a new view is the stalest)."""
        sdepth = surface if surface is not None else view.depth
        cfg = self.config
        pts_all: list[F64] = []
        ids_all: list[I64] = []
        masks: list[tuple[int, npt.NDArray[np.bool_]]] = []
        for a in assigns:
            det = dets[a.detection]
            if a.instance_id is None:
                self.unmatched_pixels += int(det.mask.sum())
                continue
            inner = _erode(det.mask, 1)
            if surface is not None:
                tol0, tol1 = cfg.surface_agreement
                inner = inner & (np.abs(surface - view.depth) <= tol0 + tol1 * view.depth)
            pts, _ = backproject(
                sdepth, view.K, view.T, inner, stride=cfg.splat_stride, max_depth=cfg.instances.max_depth
            )
            pts_all.append(pts)
            ids_all.append(np.full(pts.shape[0], a.instance_id, dtype=np.int64))
            self.colors.add_view(a.instance_id, view.color, inner)
            masks.append((a.instance_id, det.mask))
        if self.hooks is not None:  # quality needs the map's rendering
            self.quality.add_view(
                view.index,
                view.timestamp,
                view.T,
                view.K,
                view.color,
                view.depth,
                masks,
                view.predicted,
                baselines=view.baselines,
            )
            view.predicted, view.baselines = None, ()  # kept at the members' pixels only
        if pts_all:
            self.splats.observe(np.concatenate(pts_all), np.concatenate(ids_all), view.index, view.T)

    # -- read-out -------------------------------------------------------------------------
    def object_points(self, instance_id: int, use_label_splats: bool = True) -> tuple[F64, bool]:
        """Semantic points of an instance: its Label Splats, else its association voxel centres."""
        if use_label_splats and self.config.label_splats.enabled:
            p = self._splat_points().get(instance_id)
            if p is not None and p.shape[0] >= self.config.min_points:
                return p, True
        inst = self.instances.instances[instance_id]
        return key_centers(inst.key_array(), self.config.instances.voxel_size), False

    def _splat_points(self) -> dict[int, F64]:
        """Label Splat positions per resolved instance (``LabelSplats.points_by_instance``), kept until a
        splat is added or an instance changes (a publish reads every object's points twice)."""
        key = (len(self.splats), self.instances.revision)
        got = self._splat_groups
        if got is None or got[0] != key:
            got = (key, self.splats.points_by_instance(self.instances.resolve))
            self._splat_groups = got
        return got[1]

    def _box(self, instance_id: int, pts: F64) -> OBB:
        """``object_box`` of an object's points, kept per object while its points are the same (by
        content): most objects do not change between two publishes."""
        digest = hashlib.blake2b(np.ascontiguousarray(pts).tobytes(), digest_size=16).digest()
        got = self._boxes.get(instance_id)
        if got is None or got[0] != digest:
            got = (digest, object_box(pts)[0])
            self._boxes[instance_id] = got
        return got[1]

    def objects(self, use_label_splats: bool = True) -> list[ObjectState]:
        with self.lock:
            return self._objects(use_label_splats)

    def _objects(self, use_label_splats: bool) -> list[ObjectState]:
        out: list[ObjectState] = []
        gen = self.map_generation() if self.hooks is not None else None
        cell = self.config.label_splats.splat_voxel
        for inst in self.instances.active():
            pts, from_splats = self.object_points(inst.id, use_label_splats)
            if pts.shape[0] < 1:
                continue
            box = self._box(inst.id, pts) if self.config.centroid == "fit" else obb_pca(pts)
            total = sum(inst.label_votes.values()) or 1.0
            cands = tuple(
                LabelCandidate(label=lab, confidence=min(1.0, v / total))
                for lab, v in sorted(inst.label_votes.items(), key=lambda kv: -kv[1])[:3]
            )
            out.append(
                ObjectState(
                    id=inst.id,
                    label=inst.label,
                    label_confidence=min(1.0, inst.label_confidence),
                    candidates=cands,
                    centroid=centroid(pts) if self.config.centroid == "mean" else box.center,
                    aabb=aabb(pts),
                    obb=box,
                    coverage=(
                        surface_coverage(np.concatenate([pts, self.completed_of(inst.id)]), box, cell)
                        if from_splats
                        else 0.0
                    ),
                    quality=self.quality.quality(inst.id, gen),
                    first_seen=inst.first_seen,
                    last_seen=inst.last_seen,
                    status=inst.status,
                    points=int(pts.shape[0]),
                    from_label_splats=from_splats,
                )
            )
        return out

    def instance_ids_at(self, points: F64) -> I64:
        """Instance id per 3D point (-1 none): Label Splats first (nearest within one cell), then voxels."""
        with self.lock:
            return self._instance_ids_at(points)

    def _instance_ids_at(self, points: F64) -> I64:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        ids = self.instances.instance_ids_at(p)
        if len(self.splats):
            from scipy.spatial import cKDTree

            tree = cKDTree(self.splats.positions)
            d, j = tree.query(p, k=1, distance_upper_bound=self.config.label_splats.splat_voxel * 1.5)
            sid = self.splats.instance_ids(self.instances.resolve)
            hit = np.isfinite(d)
            ids = np.where(hit, sid[np.minimum(j, len(sid) - 1)], ids)
        return ids
