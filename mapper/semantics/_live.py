"""Live mapping with semantics: the loop ``cogreal demo`` runs in a thread.

``run_live_mapping(source, store_url, stop_event)`` maps a dataset frame by frame (TSDF fusion on the
dataset's poses, semantics beside it at ``rate_hz``) and publishes a Scene Model version every
``publish.interval_s`` into the store at ``store_url`` while it runs, then a final one.
``start_live_mapping`` does the same in a daemon thread and returns a handle.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from mapper._artifacts import publish_artifacts
from mapper._beacon import IngestBeacon
from mapper._stream import FrameStream
from mapper.datasets._align import GravityAlignConfig, gravity_align
from scene_model import AgentStateStore, SceneLayout, SceneModelError, open_store

from ._baselines import BaselineConfig, MissionSource, ReinspectBaselines
from ._errors import SemanticsInputError
from ._learned import LearnedSegmenter
from ._learned_config import LearnedSegmenterConfig
from ._model_fetch import model_files_present
from ._process import ProcessSegmenter
from ._publish import MapState, PublishConfig, ScenePublisher
from ._runner import RunnerStats
from ._segmenter import GroundTruthSegmenter, HttpSegmenter, Segmenter
from ._semantic_mapper import SemanticMapper, SemanticsConfig

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]


class LiveConfig(BaseModel):
    """Settings of a live mapping run (data: presets are instances)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    semantics: SemanticsConfig = SemanticsConfig(background_integration=True)
    publish: PublishConfig = PublishConfig(clock="wall")
    preset: str | None = Field(default=None, description="mapper preset (default: by dataset kind)")
    mapper_overrides: dict[str, Any] = Field(
        default_factory=dict, description="partial MapperConfig merged over the preset"
    )
    fusion_voxel: float | None = Field(default=None, gt=0, description="TSDF voxel, metres (preset's)")
    synthetic_size: tuple[int, int] = Field(
        default=(320, 240), description="width, height of the bundled scene"
    )
    synthetic_frames: int = Field(default=240, gt=0)
    gaussians: bool = Field(default=True, description="run the mapper's Gaussians (background thread)")
    pace: float | None = Field(
        default=1.0, description="1 = the dataset's real time, None = as fast as possible"
    )
    segmenter: Literal["auto", "ground-truth", "http", "learned", "none"] = Field(
        default="auto",
        description="auto: ground truth on synthetic data, else the learned one when its weights are installed",
    )
    segmenter_url: str | None = None
    learned: LearnedSegmenterConfig = Field(
        default_factory=LearnedSegmenterConfig, description="segmenter='learned': the detector's config"
    )
    segmenter_process: bool = Field(
        default=False,
        description="run the learned segmenter in a process of its own (``ProcessSegmenter``): its Python "
        "graph interpreter then never holds the mapper's GIL and a crash in it cannot take the mapper down "
        "(off by default: on ICL it did not raise the mapper's frame rate, see docs/semantics.md)",
    )
    max_frames: int | None = Field(default=None, gt=0)
    baselines: BaselineConfig = Field(
        default_factory=BaselineConfig,
        description="a map baseline held per active reinspect mission (read from the store's agent tables) "
        "while the semantic layer predicts (``mapper/semantics/_baselines.py``)",
    )
    gravity_align: GravityAlignConfig = Field(
        default_factory=GravityAlignConfig,
        description="real data: rotate the dataset's world to z up, floor at z = 0 (mode='off': keep it)",
    )


class LiveMappingResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    frames: int
    versions: list[int]
    fps: float = Field(description="frames per wall-clock second of the whole loop")
    objects: int
    label_splats: int
    segmenter: RunnerStats | None
    wall_s: float
    stopped: bool
    alignment: str = Field(
        default="none", description="how the dataset was gravity-aligned: imu/floor/camera/fixed/none"
    )
    baselines_held: dict[str, int] = Field(
        default_factory=dict, description="reinspect baselines held during the run: key -> generation"
    )
    baseline_renders: int = Field(default=0, description="frames rendered by a held baseline")
    baseline_s: float = Field(default=0.0, description="seconds spent copying and rendering baselines")
    baseline_skipped: int = Field(default=0, description="polls at which a mission found no free place")
    baseline_errors: int = Field(default=0, description="polls whose read of the missions failed")


class FusionHooks:
    """``MapHooks`` over the mapper's ``TSDFFusion`` (raycast depth = the SDF surface, raycast colour = the
    rendering); one raycast per pose serves both.

    ``yield_to_writer``: the raycast runs on the calling thread alone and lets a waiting ``integrate`` go
    first (``TSDFFusion.raycast``); None (default) = when called from another thread than the one that
    made the hooks (the mapper's): the semantic-integration thread never holds up an ingest."""

    def __init__(self, fusion: Any, *, yield_to_writer: bool | None = None) -> None:
        self.fusion = fusion
        self.yield_to_writer = yield_to_writer
        self.idle: Any = None  # an IdleGate (the SemanticMapper sets itself): pause while the mapper ingests
        self._owner = threading.get_ident()
        self._key: bytes | None = None
        self._result: Any = None
        self._lock = threading.Lock()  # the mapper's thread renders, the integration thread raycasts

    def _raycast(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None
    ) -> Any:
        from mapper.datasets import Intrinsics

        fused = int(getattr(self.fusion, "frames", 0))  # a new fused frame invalidates the cache
        # the same prior (by content: an id() can be reused by a later array) at the same map: same raycast
        tag = (
            "-"
            if prior is None
            else f"{hashlib.blake2b(prior[0].tobytes(), digest_size=8).hexdigest()}/{prior[1]}"
        )
        key = T_world_cam.tobytes() + K.tobytes() + bytes(f"{width}x{height}@{fused}:{tag}", "ascii")
        with self._lock:
            if key != self._key:
                intr = Intrinsics(width=width, height=height, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
                y = self.yield_to_writer
                if y is None:
                    y = threading.get_ident() != self._owner
                self._result = self.fusion.raycast(
                    intr, T_world_cam, yield_to_writer=y, idle=self.idle if y else None, prior=prior
                )
                self._key = key
            return self._result

    def surface_points(self) -> F64:
        """``[N, 3]`` the fused surface's points (surface completion at the end of a run)."""
        pts, _ = self.fusion.surface_points()
        out: F64 = np.asarray(pts, np.float64)
        return out

    def generation(self) -> int:
        """Frames the TSDF has fused: a rendering taken at a lower count is stale (per-object quality)."""
        return int(getattr(self.fusion, "frames", 0))

    def surface_depth(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> F32 | None:
        d: F32 = self._raycast(T_world_cam, K, width, height, prior).depth
        return d

    def render_color(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> U8 | None:
        return _to_u8(self._raycast(T_world_cam, K, width, height, prior).color)

    def snapshot(self) -> FrozenHooks:
        """The map frozen as it is now (``TSDFFusion.snapshot``), rendering like ``render_color``: a
        semantic baseline (``SemanticMapper.hold_baseline``)."""
        return FrozenHooks(self.fusion.snapshot())


def _to_u8(c: F32) -> U8:
    out: U8 = np.round(np.clip(c, 0, 1) * 255).astype(np.uint8)
    return out


def _intrinsics(K: F64, width: int, height: int) -> Any:
    from mapper.datasets import Intrinsics

    return Intrinsics(width=width, height=height, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])


class FrozenHooks:
    """``render_color`` over a frozen ``TSDFSnapshot`` (``FusionHooks.snapshot()``) and its ``generation``:
    what the semantic layer renders a held baseline with."""

    def __init__(self, snapshot: Any) -> None:
        self.snap = snapshot

    @property
    def generation(self) -> int:
        return int(self.snap.frames)

    def render_color(
        self, T_world_cam: F64, K: F64, width: int, height: int, prior: tuple[F32, float] | None = None
    ) -> U8 | None:
        return _to_u8(self.snap.raycast(_intrinsics(K, width, height), T_world_cam, prior).color)


def resolve_source(source: SceneLayout | str | Path | Any | None, config: LiveConfig) -> Any:
    """A dataset for ``source``: None (bundled synthetic scene), a ``SceneLayout``, a layout .json, a
    bundled layout name, a dataset directory (Redwood/TUM/Replica), or a dataset object."""
    from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset

    w, h = config.synthetic_size
    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(w, h)
    traj = OrbitTrajectory(frames=config.synthetic_frames)
    if source is None or isinstance(source, SceneLayout):
        return SyntheticDataset(source, intrinsics=K, trajectory=traj)
    if isinstance(source, str | Path):
        p = Path(source)
        if p.is_dir():
            return _open_directory(p)
        return SyntheticDataset(str(source), intrinsics=K, trajectory=traj)
    if hasattr(source, "__getitem__") and hasattr(source, "__len__"):
        return source
    raise SemanticsInputError("source", f"cannot map {type(source).__name__}")


def _open_directory(p: Path) -> Any:
    from mapper.datasets import open_dataset

    return open_dataset(str(p))


def _learned(config: LiveConfig) -> Segmenter:
    if config.segmenter_process:
        return ProcessSegmenter(functools.partial(LearnedSegmenter, config.learned))
    return LearnedSegmenter(config.learned)


def make_segmenter(config: LiveConfig, dataset: Any) -> Segmenter | None:
    if config.segmenter == "none":
        return None
    if config.segmenter == "http":
        if not config.segmenter_url:
            raise SemanticsInputError("segmenter_url", "the http segmenter needs a URL")
        return HttpSegmenter(config.segmenter_url)
    if config.segmenter == "learned":
        return _learned(config)
    layout = getattr(dataset, "layout", None)
    if layout is None:
        # real data has no ground-truth masks: the learned segmenter when its weights are installed
        # (auto), else geometry only unless a server is given
        if config.segmenter == "auto" and model_files_present(config.learned.model, config.learned.model_dir):
            return _learned(config)
        return None
    return GroundTruthSegmenter(layout)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def build_mapper(dataset: Any, config: LiveConfig) -> Any:
    """The mapper's ``Mapper`` for ``dataset`` (its poses as the external source)."""
    from mapper._config import load_preset, preset_names
    from mapper._mapper import Mapper
    from mapper._poses import ExternalPoses

    name = config.preset
    if name is None:
        name = "synthetic" if hasattr(dataset, "layout") else "icl"
        name = name if name in preset_names() else preset_names()[0]
    over: dict[str, Any] = {
        # noise-weighted fusion gives a far surface ~0.01 weight per view: a raycast threshold of 1
        # hides it from the semantic hooks and from the renderer
        "fusion": {"raycast_weight_threshold": 0.01},
    }
    if config.fusion_voxel is not None:
        over["fusion"]["voxel_size"] = config.fusion_voxel
    if not config.gaussians:
        over["gaussians"] = {"enabled": False}
    mcfg = load_preset(name, _merge(over, config.mapper_overrides))
    if isinstance(dataset, FrameStream):  # a live source: its camera once known, its pose stream as it fills
        return Mapper(mcfg, dataset.wait_ready(), dataset.external_poses())
    ref = dataset.reference_trajectory()
    external = ExternalPoses(list(ref), mcfg.pose.time_offset, mcfg.pose.max_gap) if ref else None
    return Mapper(mcfg, dataset.intrinsics, external)


def run_live_mapping(
    source: SceneLayout | str | Path | Any | None,
    store_url: str,
    stop_event: threading.Event | None = None,
    config: LiveConfig | None = None,
    *,
    segmenter: Segmenter | None = None,
    on_version: Callable[[int], None] | None = None,
    on_done: Callable[[Any], None] | None = None,
    beacon: IngestBeacon | None = None,
    missions: MissionSource | None = None,
) -> LiveMappingResult:
    """Map ``source`` and publish Scene Model versions into ``store_url`` as it goes (blocking).

    Real (non-synthetic) datasets are first gravity-aligned (``config.gravity_align``,
    ``mapper.datasets.gravity_align``): z up, floor at z = 0, as the Scene Model expects.

    ``source``: None = the bundled synthetic living room; see ``resolve_source``. The geometric part is
    ``mapper.Mapper`` (pose source, TSDF fusion, Gaussians in a background thread); the semantic layer
    runs beside it at ``config.semantics.rate_hz``. Stops early when ``stop_event`` is set (a final
    version is still published). Every publish also writes the Gaussians' ``instance`` column.

    ``source`` may also be a started ``mapper._stream.FrameStream`` (live ROS 2 input, ``mapper.ros2``):
    it is mapped as its frames arrive (no pacing, no gravity alignment: a robot's map frame is already z
    up) until it ends or ``stop_event`` is set; the caller closes it. ``on_done(mapper)`` runs after the
    final version, before the mapper stops (to save its mesh, trajectory, ...).

    ``beacon`` (the writer's side of a ``mapper.IngestBeacon``) is lit while the mapper works on a frame
    (its ingest and the semantic layer's ``add_frame``), so that work of other processes that reads it
    (the remote-stereo render process: ``StereoSettings.ingest_beacon``) waits meanwhile.

    Reinspect baselines (``config.baselines``, when the semantic layer predicts): before each frame (at most
    every ``poll_s``) the scene's active reinspect missions are read from ``missions`` (default: the agent
    tables of the store at ``store_url``, where ``cogreal serve`` on the same store keeps them; an
    in-memory store has none) and a baseline of the map is held per mission (``ReinspectBaselines``).
    """
    import torch

    cfg = config or LiveConfig()
    stop = stop_event or threading.Event()
    stream = source if isinstance(source, FrameStream) else None
    dataset = stream if stream is not None else gravity_align(resolve_source(source, cfg), cfg.gravity_align)
    seg = segmenter if segmenter is not None else make_segmenter(cfg, dataset)
    mapper = build_mapper(dataset, cfg)
    hooks = FusionHooks(mapper.fusion)
    sem = SemanticMapper(seg, cfg.semantics, hooks=hooks) if seg is not None else None
    if sem is not None and sem.predicts():  # the map renders a segmented frame before fusing it
        mapper.before_fuse = sem.predict_frame
    store = open_store(store_url)
    publisher = ScenePublisher(store, cfg.publish)
    watch, own_missions = _baseline_watch(sem, cfg, store_url, missions)
    fps_hint = float(getattr(dataset, "fps", 30.0) or 30.0)
    if stream is not None:
        frames_in: Any = stream.frames(stop)
        n = cfg.max_frames
    else:
        ds: Any = dataset
        n = len(ds) if cfg.max_frames is None else min(len(ds), cfg.max_frames)
        frames_in = (ds[i] for i in range(n))
    capture_time = getattr(stream, "capture_time", None) if stream is not None else None
    t0 = time.perf_counter()
    frames = 0
    last_ts = 0.0
    last_artifacts = -1e9

    def publish(clock_t: float, force: bool) -> None:
        if not force and not publisher.due(clock_t):
            return
        base = mapper.scene_model(max(1, publisher.version + 1), timestamp=max(0.0, last_ts))
        if base.robot is not None and capture_time is not None:
            # the newest fused frame's pose, stamped on the robot's clock (a live source's frame times
            # start at its first message): a reader on that clock can tell which frames the map holds
            stamp = capture_time(base.robot.timestamp)
            if stamp is not None and math.isfinite(stamp) and stamp >= 0.0:
                base = base.model_copy(update={"robot": base.robot.model_copy(update={"timestamp": stamp})})
        gm = mapper.gaussians
        if sem is not None and gm is not None and len(gm.model):
            with gm.lock:
                means = gm.model.means.detach().cpu().numpy().astype(np.float64)
                ids = torch.from_numpy(sem.instance_ids_at(means))
                if len(gm.model) == len(ids):
                    gm.model.instance = ids  # the Gaussians carry their object's id
        state: Any = sem if sem is not None else _Empty()
        v = publisher.maybe_publish(state, clock_t, MapState.of(base), force=True)
        nonlocal last_artifacts
        every = cfg.publish.artifacts_interval_s
        if v is not None and every is not None and (force or clock_t - last_artifacts >= every):
            last_artifacts = clock_t
            publish_artifacts(store, v, mapper, cfg.publish.scene_id)
        if v is not None and on_version is not None:
            on_version(v)

    K = mapper.K.matrix()  # the camera the mapper fuses with (built once, not per frame)
    mapper.start()
    try:
        for i, f in enumerate(frames_in):
            if stop.is_set() or (n is not None and i >= n):
                break
            if watch is not None:  # a reinspect mission started since: the map as it is now is its baseline
                watch.poll()
            with beacon.frame() if beacon is not None else contextlib.nullcontext():
                if sem is not None:
                    with sem.ingesting():  # the semantic threads fill the mapper's idle time after the frame
                        res = mapper.ingest(f)
                        if res.pose is not None:
                            T = res.pose.T_world_cam
                            sem.add_frame(f.index, f.timestamp, f.color, f.depth, K, T, f.instance)
                else:
                    res = mapper.ingest(f)
            frames += 1
            last_ts = f.timestamp
            wall = time.perf_counter() - t0
            publish(f.timestamp if cfg.publish.clock == "dataset" else wall, force=False)
            if stream is None and cfg.pace is not None and cfg.pace > 0:
                ahead = (i + 1) / (fps_hint * cfg.pace) - (time.perf_counter() - t0)
                if ahead > 0:
                    stop.wait(ahead)
        if sem is not None:
            sem.finish()
        if frames:
            wall = time.perf_counter() - t0
            publish(last_ts if cfg.publish.clock == "dataset" else wall, force=True)
        if on_done is not None:
            on_done(mapper)
    finally:
        mapper.stop()
        if watch is not None:
            watch.close()
        if own_missions is not None:
            own_missions.close()
        if sem is not None:
            sem.close()
        if segmenter is None and isinstance(seg, ProcessSegmenter):
            seg.close()  # ours: stop its process
        store.close()
    wall = time.perf_counter() - t0
    return LiveMappingResult(
        frames=frames,
        versions=publisher.published_versions,
        fps=frames / wall if wall > 0 else 0.0,
        objects=len(sem.objects()) if sem is not None else 0,
        label_splats=len(sem.splats) if sem is not None else 0,
        segmenter=sem.stats() if sem is not None else None,
        wall_s=wall,
        stopped=stop.is_set(),
        alignment=getattr(getattr(dataset, "alignment", None), "method", "none"),
        baselines_held=dict(watch.held) if watch is not None else {},
        baseline_renders=sem.baseline_renders if sem is not None else 0,
        baseline_s=sem.baseline_s if sem is not None else 0.0,
        baseline_skipped=watch.skipped if watch is not None else 0,
        baseline_errors=watch.errors if watch is not None else 0,
    )


def _baseline_watch(
    sem: SemanticMapper | None, cfg: LiveConfig, store_url: str, missions: MissionSource | None
) -> tuple[ReinspectBaselines | None, AgentStateStore | None]:
    """The reinspect baselines' watch (None when off or without the prediction) and the agent store it
    opened on ``store_url`` (to close; None when ``missions`` was given)."""
    if sem is None or not cfg.baselines.enabled or not sem.predicts() or cfg.semantics.quality_baselines == 0:
        return None, None
    own: AgentStateStore | None = None
    if missions is None:
        try:
            own = AgentStateStore(store_url)
        except SceneModelError:
            return None, None
        if own.in_memory:  # a private database: no tool server writes missions into it
            own.close()
            return None, None
        missions = own
    scene = cfg.baselines.scene_id or cfg.publish.scene_id
    return ReinspectBaselines(sem, missions, scene, cfg.baselines, limit=cfg.semantics.quality_baselines), own


class _Empty:
    """Stand-in semantic state for geometry-only runs (no segmenter)."""

    def __init__(self) -> None:
        from ._instances import InstanceMap

        self.instances = InstanceMap()

    def objects(self, use_label_splats: bool = True) -> list[Any]:
        return []


class LiveMappingHandle:
    """A live mapping run in a daemon thread: ``stop()``, ``join()``, ``result``/``error``."""

    def __init__(self, thread: threading.Thread, stop_event: threading.Event) -> None:
        self.thread, self.stop_event = thread, stop_event
        self.result: LiveMappingResult | None = None
        self.error: BaseException | None = None
        self.versions: list[int] = []

    def stop(self) -> None:
        self.stop_event.set()

    def join(self, timeout_s: float | None = None) -> LiveMappingResult | None:
        self.thread.join(timeout_s)
        if self.error is not None:
            raise self.error
        return self.result


def start_live_mapping(
    source: SceneLayout | str | Path | Any | None,
    store_url: str,
    config: LiveConfig | None = None,
    *,
    segmenter: Segmenter | None = None,
    beacon: IngestBeacon | None = None,
    missions: MissionSource | None = None,
) -> LiveMappingHandle:
    """``run_live_mapping`` in a daemon thread."""
    stop = threading.Event()
    holder: dict[str, LiveMappingHandle] = {}

    def _run() -> None:
        h = holder["h"]
        try:
            h.result = run_live_mapping(
                source,
                store_url,
                stop,
                config,
                segmenter=segmenter,
                on_version=h.versions.append,
                beacon=beacon,
                missions=missions,
            )
        except BaseException as exc:  # handed to join()
            h.error = exc

    t = threading.Thread(target=_run, name="live-mapping", daemon=True)
    holder["h"] = LiveMappingHandle(t, stop)
    t.start()
    return holder["h"]
