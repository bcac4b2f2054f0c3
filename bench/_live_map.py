"""The benchmark's live map: the robot camera's RGB-D mapped by the project's own live mapper
(``mapper.semantics.run_live_mapping``, the loop ``cogreal demo`` and ``cogreal map ros2`` run: TSDF
fusion on the robot's poses, the semantic layer, per-object quality), and that mapper's per-object
quality copied onto the benchmark's Scene Model (the one the tools and the reinspect missions read).

Frames reach the mapper as a ``mapper.FrameStream``:

* ROS 2: ``mapper.ros2.Ros2Source`` itself (the live ingest of ``cogreal map ros2``) subscribed to the
  peer's ``camera/*`` topics over DDS (colour, 32FC1 depth, CameraInfo, the camera's ``PoseStamped``);
* the simulator and the VDA 5050 vehicle (VDA 5050 carries no camera): ``HostFrames``, frames the
  benchmark renders at the pose the robot reports.

Segmentation is the simulated robot's ground truth (``GroundTruthSegmenter``: the renderer's instance mask
at the frame's pose; over ROS 2 it is rendered here at the pose the frame was fused with, ``TruthFrames``),
so the quality numbers measure the map, not a detector. Quality is the mapper's own
(``mapper.semantics.QualityTracker``): PSNR of the current map's rendering against the observed pixels of
the object, pooled over its up to 8 viewpoint-diverse segmented views. The live mapper's objects have its
own ids; each is matched to a ground-truth layout object (same label, nearest centre) and through the
corpus's ``gt_of`` to the benchmark scene's objects, whose ``quality`` / ``coverage`` it then sets
(``reset`` first clears the corpus's recorded quality: an object the live map never measured has none; an
object no live object is any more, merged into a neighbour or removed, has none again: ``synced_objects``).
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mapper import ExternalPoses
from mapper.datasets import Frame, Intrinsics, PoseSample
from mapper.semantics import (
    BaselineConfig,
    GroundTruthSegmenter,
    LiveConfig,
    PublishConfig,
    SemanticsConfig,
    start_live_mapping,
)
from scene_model import ObjectQuality, SceneLayout, SceneModel, SceneObject, SceneStoreAPI, open_store
from tools.robots._camera import RobotCamera

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]
I32 = npt.NDArray[np.int32]

LIVE_SCENE = "robot-live"


class HostFrames:
    """A ``FrameStream`` of frames the benchmark renders (the simulator's / VDA 5050 vehicle's camera):
    ``add`` a view with its camera pose; the pose goes into the stream's ``ExternalPoses`` at the frame's
    time, so the mapper fuses it at exactly that pose.

    Frames wait for the mapper in a queue: the newest ``stream_keep`` of the continuous stream (older
    ones are dropped when the mapper falls behind, as the ROS 2 ingest does) plus every key frame (the
    view taken on reaching a waypoint: a reinspect mission's viewpoints are why it drove there, so a
    deployment keeps them; at most ``key_keep``)."""

    name = "robot-camera"

    def __init__(self, K: Intrinsics, stream_keep: int = 4, key_keep: int = 16) -> None:
        self.K = K
        self._poses = ExternalPoses(max_gap=1e9)
        self._queue: list[tuple[Frame, bool]] = []
        self._stream_keep, self._key_keep = stream_keep, key_keep
        self._t0 = time.monotonic()
        self._t0_wall = time.time()  # stream time t is wall clock t0_wall + t
        self._last_t = -math.inf
        self._n = 0
        self.dropped = 0
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)

    def start(self) -> None:
        return None

    def wait_ready(self, stop: threading.Event | None = None) -> Intrinsics:
        return self.K

    def external_poses(self) -> ExternalPoses:
        return self._poses

    def wall_of(self, t: float) -> float:
        """The wall-clock (``time.time()``) capture time of stream time ``t``."""
        return self._t0_wall + t

    def add(self, color: U8, depth: F32, T_world_cam: F64, instance: I32 | None, key: bool = False) -> None:
        with self._lock:
            t = max(time.monotonic() - self._t0, self._last_t + 1e-3)
            self._last_t = t
            self._poses.push(PoseSample(timestamp=t, T=np.asarray(T_world_cam, np.float64)))
            f = Frame(
                index=self._n,
                timestamp=t,
                color=color,
                depth=depth,
                intrinsics=self.K,
                T_world_cam=np.asarray(T_world_cam, np.float64),
                instance=instance,
            )
            self._n += 1
            self._queue.append((f, key))
            for kind, keep in ((False, self._stream_keep), (True, self._key_keep)):
                mine = [i for i, (_, k) in enumerate(self._queue) if k is kind]
                for i in reversed(mine[: max(0, len(mine) - keep)]):  # the mapper fell behind: oldest first
                    del self._queue[i]
                    self.dropped += 1
            self._ready.notify()

    def frames(self, stop: threading.Event | None = None) -> Iterator[Frame]:
        while not self._closed.is_set() and not (stop is not None and stop.is_set()):
            with self._lock:
                if not self._queue:
                    self._ready.wait(0.05)
                    continue
                f, _ = self._queue.pop(0)
            yield f

    def close(self) -> None:
        self._closed.set()


class TruthFrames:
    """A ``FrameStream`` over another (``Ros2Source``) whose frames get the ground-truth instance mask
    rendered at the pose the mapper will fuse them with (the stream's ``ExternalPoses`` at the frame's
    time): the simulated robot's segmentation."""

    def __init__(self, inner: Any, camera: RobotCamera) -> None:
        self.inner, self.camera = inner, camera
        self.name = f"{inner.name}+truth"

    def start(self) -> None:
        self.inner.start()

    def wait_ready(self, stop: threading.Event | None = None) -> Intrinsics:
        K: Intrinsics = self.inner.wait_ready(stop)
        return K

    def external_poses(self) -> ExternalPoses | None:
        p: ExternalPoses | None = self.inner.external_poses()
        return p

    def frames(self, stop: threading.Event | None = None) -> Iterator[Frame]:
        poses = self.inner.external_poses()
        for f in self.inner.frames(stop):
            T = None if poses is None else poses.pose_at(f.timestamp)
            if T is None:
                inst = np.zeros(f.depth.shape, np.int32)  # not fused without a pose anyway
            else:
                inst = self.camera.render_at(T, f.intrinsics)[2]
            yield f.model_copy(update={"instance": inst})

    def wall_of(self, t: float) -> float | None:
        """The capture time of stream time ``t`` on the peer's ROS clock (system time, one host)."""
        stamp: float | None = self.inner.capture_time(t)
        return stamp

    def close(self) -> None:
        self.inner.close()


def match_layout(objects: tuple[SceneObject, ...], layout: SceneLayout) -> dict[int, SceneObject]:
    """Layout id -> the live object that is it: same label, centre within the object's half extent +
    0.3 m (floor plane), nearest pairs first, one to one. The benchmark knows the ground truth."""
    pairs: list[tuple[float, int, int]] = []
    for i, o in enumerate(objects):
        for g in layout.objects:
            if g.label != o.label:
                continue
            d = math.hypot(o.centroid[0] - g.center[0], o.centroid[1] - g.center[1])
            if d <= max(g.size[0], g.size[1]) / 2 + 0.3:
                pairs.append((d, i, g.id))
    out: dict[int, SceneObject] = {}
    used: set[int] = set()
    for _, i, lid in sorted(pairs):
        if i in used or lid in out:
            continue
        used.add(i)
        out[lid] = objects[i]
    return out


def synced_objects(
    objects: tuple[SceneObject, ...],
    live_objects: tuple[SceneObject, ...],
    layout: SceneLayout,
    gt_of: dict[int, int | None],
) -> tuple[SceneObject, ...]:
    """The benchmark scene's ``objects`` with each ground-truth object's ``quality`` / ``coverage`` from the
    active live object that is it now (``match_layout``), and with none when no live object is it now
    (never seen, or its live instance was merged into a neighbour's or removed since: a number kept from a
    live instance that no longer exists is not the live map's, and made such an object a re-observation
    target that no mission could re-measure). Objects without a ground-truth id keep theirs."""
    by_layout = match_layout(live_objects, layout)
    out = []
    for o in objects:
        lid = gt_of.get(o.id)
        if lid is None:
            out.append(o)
            continue
        m = by_layout.get(lid)
        q, c = (ObjectQuality(), 0.0) if m is None else (m.quality, m.coverage)
        out.append(o.model_copy(update={"quality": q, "coverage": c}))
    return tuple(out)


class ProjectMap:
    """The project's live mapper over ``stream`` in its own thread, publishing into a private store;
    ``sync`` copies the newest live version's per-object quality onto the benchmark's scene."""

    def __init__(
        self,
        stream: Any,
        layout: SceneLayout,
        gt_of: dict[int, int | None],
        *,
        publish_interval_s: float = 1.0,
        voxel_m: float = 0.02,  # bench/robot_loop.py --voxel: why 2 cm
        max_weight: float | None = None,  # bench/robot_loop.py --max-weight
        gaussians: bool = False,
        quality_refresh: int = 8,
        quality_predict: bool = True,
        missions: Any = None,
        missions_scene: str | None = None,
    ) -> None:
        self.stream, self.layout, self.gt_of = stream, layout, gt_of
        self._dir = Path(tempfile.mkdtemp(prefix="robot_live_map_"))
        self.url = f"sqlite:///{self._dir / 'live.db'}"
        cfg = LiveConfig(
            preset="synthetic",
            pace=None,
            gaussians=gaussians,
            fusion_voxel=voxel_m,
            mapper_overrides={"pose": {"source": "external"}}
            | ({} if max_weight is None else {"fusion": {"max_weight": max_weight}}),
            # every robot frame (2 per second) is segmented and integrated before the next one is fused
            # (the mapper's synchronous mode, ``cogreal map ros2 --semantic-sync``): in the background mode
            # a loaded 2-core host integrated 21 of 298 frames, and a reinspect view rarely reached the
            # per-object quality at all
            # quality: up to 8 stale views re-rendered per integrated frame (those of the objects the frame
            # observed first: one object's whole pool of 8), so a reinspected object's PSNR in the version
            # that fused the mission's frames is that map's on all its views, not old maps' scores
            semantics=SemanticsConfig(
                background_integration=False,
                synchronous=True,
                rate_hz=10.0,
                quality_refresh_views=quality_refresh,
                # each segmented frame rendered by the map before it fuses it: the reinspect report
                # compares the same views before and after (ObjectQuality.view_scores)
                quality_predict=quality_predict,
            ),
            publish=PublishConfig(
                clock="wall", interval_s=publish_interval_s, scene_id=LIVE_SCENE, artifacts_interval_s=None
            ),
            # a baseline of the map per running reinspect mission of the benchmark's scene (``missions``:
            # the tools' agent state), so a mission's new views are also rendered by the map as it was when
            # the mission started (the reinspect report's "before" for them)
            baselines=BaselineConfig(enabled=missions is not None, scene_id=missions_scene),
        )
        stream.start()  # the caller starts a live source (as cogreal map ros2 does)
        self.handle = start_live_mapping(
            stream, self.url, cfg, segmenter=GroundTruthSegmenter(layout), missions=missions
        )
        self._live = open_store(self.url)
        self.synced_version = 0
        self.synced_at = -math.inf  # time.monotonic() of the last sync that published

    def latest(self) -> SceneModel | None:
        if self._live.latest_version(LIVE_SCENE) is None:  # nothing published yet
            return None
        return self._live.latest(LIVE_SCENE)

    def wait_version(self, after: float, timeout_s: float) -> bool:
        """Until the live mapper has published a version after monotonic time ``after``."""
        end = time.monotonic() + timeout_s
        seen = self.handle.versions[-1] if self.handle.versions else 0
        while time.monotonic() < end:
            if self.handle.error is not None:
                raise self.handle.error
            if self.handle.versions and self.handle.versions[-1] != seen and time.monotonic() > after:
                return True
            time.sleep(0.05)
        return False

    def reset(self, store: SceneStoreAPI, scene_id: str) -> None:
        """Publish the benchmark scene's next version with no quality on any object: from here on every
        number is the live mapper's (the corpus's own recorded quality is not this robot's map)."""
        last = store.latest(scene_id)
        objs = tuple(o.model_copy(update={"quality": ObjectQuality(), "coverage": 0.0}) for o in last.objects)
        store.publish(
            last.model_copy(
                update={"version": last.version + 1, "timestamp": last.timestamp + 1.0, "objects": objs}
            )
        )

    def sync(self, store: SceneStoreAPI, scene_id: str) -> SceneModel | None:
        """When the live mapper published a newer version: the benchmark scene's next version with every
        ground-truth object's quality / coverage from it (``synced_objects``: none for an object no live
        object is now). Returns it (None: nothing new)."""
        if self.handle.error is not None:
            raise self.handle.error
        live = self.latest()
        if live is None or live.version <= self.synced_version:
            return None
        self.synced_version = live.version
        last = store.latest(scene_id)
        upd: dict[str, Any] = {
            "version": last.version + 1,
            "timestamp": last.timestamp + 1.0,
            "objects": synced_objects(last.objects, live.active_objects, self.layout, self.gt_of),
        }
        fused = self.fused_until(live)
        if live.robot is not None and fused is not None:
            # the robot pose of the newest fused frame, stamped with its capture time on the tools' clock:
            # the reinspect report's "the map holds every frame up to the mission's end"
            upd["robot"] = live.robot.model_copy(update={"timestamp": fused})
        nxt = last.model_copy(update=upd)
        store.publish(nxt)
        self.synced_at = time.monotonic()
        return nxt

    def fused_until(self, live: SceneModel | None = None) -> float | None:
        """The wall-clock capture time of the newest frame the live map has fused (its robot pose's
        stream time, mapped by the stream)."""
        live = self.latest() if live is None else live
        if live is None or live.robot is None:
            return None
        wall: float | None = self.stream.wall_of(live.robot.timestamp)
        return wall

    def wait_fused(self, until: float, timeout_s: float) -> bool:
        """Until the live map has fused the frames captured up to wall-clock time ``until``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.handle.error is not None:
                raise self.handle.error
            f = self.fused_until()
            if f is not None and f >= until:
                return True
            time.sleep(0.05)
        return False

    def close(self) -> dict[str, Any]:
        """Stop the mapper (its final version is published) and return its result counters."""
        self.handle.stop()
        err: BaseException | None = None
        try:
            self.handle.join(60)
        except BaseException as exc:  # reported, not raised: the benchmark's numbers still come out
            err = exc
        inner = getattr(self.stream, "inner", None)
        ingest = inner.stats().model_dump(mode="json") if inner is not None else None
        self.stream.close()
        self._live.close()
        r = self.handle.result
        return {
            "ingest": ingest,
            "host_frames_dropped": getattr(self.stream, "dropped", None),
            "frames": None if r is None else r.frames,
            "versions": None if r is None else len(r.versions),
            "objects": None if r is None else r.objects,
            "segmenter": None if r is None or r.segmenter is None else r.segmenter.model_dump(mode="json"),
            "baselines_held": None if r is None else len(r.baselines_held),
            "baseline_renders": None if r is None else r.baseline_renders,
            "baseline_s": None if r is None else round(r.baseline_s, 2),
            "baseline_skipped": None if r is None else r.baseline_skipped,
            "baseline_errors": None if r is None else r.baseline_errors,
            "error": None if err is None else repr(err),
        }
