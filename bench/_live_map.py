"""The benchmark's live map: the robot camera's RGB-D frames fused into a TSDF (the project's
``mapper.TSDFFusion``), and each object's quality measured on it and published as the next Scene
Model version (``quality.psnr_db`` / ``quality.views`` / ``quality.last_observed`` / ``coverage``), the
fields the host's reinspect missions read.

Quality of an object (what ``bench/robot_loop.py`` reports as before / after): PSNR over the object's
pixels at ``probes`` fixed viewpoints around it (at half the camera's resolution) (the robot camera at ``probe_standoff_m`` from its
footprint, on free floor), the map's raycast colour against what the camera sees there (the
synthetic renderer; its instance mask selects the object's pixels); a pixel where the map has no
surface renders black. Coverage: the fraction of those pixels where the map has a surface within
5 cm of the true depth. The probes are evaluation views (the benchmark knows the ground truth), not
frames the map was fused from; the views the robot takes on a reinspect mission are other poses.
This stands in for the mapper's own per-object quality (``mapper.semantics.QualityTracker``, over the
Gaussians' renders at its recent views); its PSNR uses that module's ``masked_sse`` / ``psnr_from_sse``.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mapper import FusionConfig, TSDFFusion
from mapper.semantics import masked_sse, psnr_from_sse
from scene_model import ObjectQuality, SceneLayout, SceneModel, SceneStoreAPI
from tools._planning import Footprint, pose_collisions
from tools.robots._camera import RobotCamera

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]


@dataclass
class CameraFrame:
    color: U8
    depth: F32
    T_world_cam: F64
    stamp: float  # host seconds (time.monotonic) when it was taken
    instance: npt.NDArray[np.int32] | None = None  # the renderer's instance mask, when at hand


@dataclass
class Measured:
    psnr_db: float | None
    coverage: float


class LiveMap:
    """Fuse frames (``add``, any thread) on a worker thread; ``measure`` and ``publish`` quality."""

    def __init__(
        self,
        layout: SceneLayout,
        gt_of: dict[int, int | None],
        camera: RobotCamera,
        obstacles: list[Footprint],
        bounds: tuple[float, float, float, float],
        radius_m: float,
        *,
        probes: int = 3,
        probe_standoff_m: float = 1.0,
        voxel_m: float = 0.04,
    ) -> None:
        self.layout = layout
        self.gt_of = gt_of
        self.camera = camera
        self.fusion = TSDFFusion(
            FusionConfig(voxel_size=voxel_m, depth_max=6.0, device="CPU:0", block_count=8000)
        )
        self._obstacles, self._bounds, self._radius = obstacles, bounds, radius_m
        self._probes_n, self._standoff = probes, probe_standoff_m
        self.probe_K = camera.K.scaled(camera.K.width // 2, camera.K.height // 2)
        self._probes: dict[int, list[tuple[F64, U8, F32, npt.NDArray[np.bool_]]]] = {}
        self._views: dict[int, int] = {}  # scene id -> fused frames that saw it
        self._last_seen: dict[int, float] = {}
        self._q: queue.Queue[CameraFrame | None] = queue.Queue()
        self._lock = threading.Lock()
        self.frames = 0
        self.fused_stamp = -math.inf  # the newest fused frame's stamp
        self._thread = threading.Thread(target=self._run, name="live-map", daemon=True)
        self._thread.start()

    # -- fusion ---------------------------------------------------------------------------------
    def add(self, frame: CameraFrame) -> None:
        self._q.put(frame)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(10)

    def wait_fused(self, stamp: float, timeout_s: float) -> bool:
        """Until a frame taken at or after ``stamp`` is fused."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.fused_stamp >= stamp:
                return True
            time.sleep(0.02)
        return False

    def _run(self) -> None:
        scene_ids: dict[int, list[int]] = {}  # layout id -> the scene ids of it (fragments share one)
        for sid, lid in self.gt_of.items():
            if lid is not None:
                scene_ids.setdefault(lid, []).append(sid)
        while True:
            f = self._q.get()
            if f is None:
                return
            with self._lock:
                self.fusion.integrate(f.depth, f.color, self.camera.K, f.T_world_cam)
                self.frames += 1
                inst = f.instance
                if inst is None:  # which objects the frame saw
                    inst = self.camera.render_at(f.T_world_cam)[2]
                ids, counts = np.unique(inst, return_counts=True)
                for lid1, n in zip(ids.tolist(), counts.tolist(), strict=True):
                    if n < 30:
                        continue
                    for sid in scene_ids.get(lid1 - 1, []):
                        self._views[sid] = self._views.get(sid, 0) + 1
                        self._last_seen[sid] = f.stamp
                self.fused_stamp = max(self.fused_stamp, f.stamp)

    # -- quality --------------------------------------------------------------------------------
    def _probe_poses(self, sid: int) -> list[tuple[F64, U8, F32, npt.NDArray[np.bool_]]]:
        if sid in self._probes:
            return self._probes[sid]
        lid = self.gt_of.get(sid)
        out: list[tuple[F64, U8, F32, npt.NDArray[np.bool_]]] = []
        if lid is not None:
            obj = next(o for o in self.layout.objects if o.id == lid)
            cx, cy = obj.center[0], obj.center[1]
            half = max(obj.size[0], obj.size[1]) / 2
            for k in range(24):
                a = 2 * math.pi * k / 24
                r = half + self._standoff
                x, y = cx + r * math.cos(a), cy + r * math.sin(a)
                if pose_collisions([(x, y)], self._obstacles, self._bounds, self._radius):
                    continue
                if any(math.hypot(x - p[0][0, 3], y - p[0][1, 3]) < 0.8 for p in out):
                    continue
                T = self.camera.pose(x, y, math.atan2(cy - y, cx - x))
                color, depth, inst = self.camera.render_at(T, self.probe_K)
                mask = inst == lid + 1
                if mask.sum() >= 10:
                    out.append((T, color, depth, mask))
                if len(out) >= self._probes_n:
                    break
        self._probes[sid] = out
        return out

    def measure(self, sid: int) -> Measured:
        probes = self._probe_poses(sid)
        sse, n, covered = 0.0, 0, 0
        with self._lock:
            for T, color, depth, mask in probes:
                r = self.fusion.raycast(self.probe_K, T)
                rendered = np.clip(np.round(r.color * 255), 0, 255).astype(np.uint8)
                s, k = masked_sse(rendered, color, mask)
                sse, n = sse + s, n + k
                covered += int((mask & (r.depth > 0) & (np.abs(r.depth - depth) < 0.05)).sum())
        return Measured(psnr_from_sse(sse, n), covered / n if n else 0.0)

    def publish(
        self, store: SceneStoreAPI, scene_id: str, ids: list[int]
    ) -> tuple[SceneModel, dict[int, Measured]]:
        """Measure ``ids`` and publish the next version with their quality; the others keep theirs."""
        got = {sid: self.measure(sid) for sid in ids}
        last = store.latest(scene_id)
        objs = []
        for o in last.objects:
            m = got.get(o.id)
            if m is None:
                objs.append(o)
                continue
            q = ObjectQuality(
                psnr_db=None if m.psnr_db is None else round(m.psnr_db, 3),
                views=self._views.get(o.id, 0),
                pixels=int(sum(p[3].sum() for p in self._probes.get(o.id, []))),
                last_observed=self._last_seen.get(o.id),
            )
            objs.append(o.model_copy(update={"quality": q, "coverage": round(min(1.0, m.coverage), 4)}))
        nxt = last.model_copy(
            update={"version": last.version + 1, "timestamp": last.timestamp + 1.0, "objects": tuple(objs)}
        )
        store.publish(nxt)
        return nxt, got
