"""The live mapper's cost per frame in the robot loop's configuration, without the robot.

    flock /tmp/bench.lock python bench/live_mapper.py [--frames 120] [--rate 0] [--profile out/live.prof]
        [--out out/live_mapper.json]

``bench/robot_loop.py`` maps its robot camera with ``bench/_live_map.py``'s ``ProjectMap`` (the project's
``mapper.semantics.run_live_mapping``: preset ``synthetic``, 2 cm TSDF voxels (``--voxel``), Gaussians off, the semantic
layer synchronous, ground-truth segmentation, per-object quality over up to 8 views with 2 stale views
re-rendered per integrated frame, a version published every wall second). This benchmark runs that same
``ProjectMap`` (the same ``LiveConfig``, by construction) over frames rendered beforehand with the robot's
own camera (``tools.robots._camera.RobotCamera``: 160 x 120, 75 deg, 1 m high, pitched 20 deg down) along a
closed path through the living room (``eval_corpus/scenes/living_room``), 0.5 s of robot time apart, so
what it times is the mapper alone.

``--rate 0`` (default): every frame is handed over as soon as the mapper takes the previous one (none is
dropped: the per-stage cost of every frame). ``--rate R``: frames arrive at R per wall second into the
robot loop's own ``HostFrames`` (newest 4 kept), as the robot's camera delivers them; ``dropped`` counts the
ones the mapper was too slow for.

Per stage (wrapped methods, wall time on whichever thread runs them): ``fusion`` (``TSDFFusion.integrate``),
``ingest`` (``Mapper.ingest``: fusion + pose), ``segmentation`` (the segmenter's ``segment``), ``add_frame``
(``SemanticMapper.add_frame``: the wait for the segmentation and its whole integration), ``surface_raycast``
(the Label Splats' surface), ``instances`` (association), ``label_splats`` (``_place``), ``quality_renders``
(``_refresh_quality``), ``quality_predict`` (``predict_frame``: the map's rendering of a segmented frame
before it is fused, on the ingest thread, inside ``ingest``; ``--no-predict`` turns it off), ``publish`` (a Scene Model version: ``map_state`` = ``Mapper.scene_model``,
``objects`` = ``ScenePublisher.maybe_publish``). ``--profile PATH``: cProfile of the mapping thread
(``pstats`` file + the top 40 by cumulative time in the JSON).

The final live Scene Model's objects (label, centroid, PSNR, views) are written too, so a change that
should not change results can be checked against an earlier run (``--compare OLD.json``).
A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import statistics
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(Path(__file__).resolve().parent))  # bench/_live_map.py

import numpy as np  # noqa: E402
from _live_map import HostFrames, ProjectMap  # noqa: E402

from mapper import ExternalPoses  # noqa: E402
from mapper.datasets import Frame, Intrinsics, PoseSample  # noqa: E402
from scene_model import SceneLayout, open_store  # noqa: E402
from tools.robots._camera import RobotCamera  # noqa: E402

F64 = np.ndarray


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# -- the path -------------------------------------------------------------------------------------


def robot_path(n: int) -> list[tuple[float, float, float]]:
    """``n`` robot poses (x, y, yaw) on an ellipse around the living room's centre (8 x 6 m room, radii
    2.6 x 1.6 m), one lap, the camera looking along the path turned 35 deg toward the centre with a slow
    +-25 deg sweep (a robot looking around as it drives)."""
    out = []
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = 4.0 + 2.6 * math.cos(a), 3.0 + 1.6 * math.sin(a)
        tangent = math.atan2(1.6 * math.cos(a), -2.6 * math.sin(a))
        yaw = tangent + math.radians(35.0) + math.radians(25.0) * math.sin(5 * a)
        out.append((x, y, yaw))
    return out


def render_frames(cam: RobotCamera, n: int, dt: float) -> list[Frame]:
    frames = []
    for i, (x, y, yaw) in enumerate(robot_path(n)):
        color, depth, inst, T = cam.render(x, y, yaw)
        frames.append(
            Frame(
                index=i,
                timestamp=(i + 1) * dt,
                color=color,
                depth=depth,
                intrinsics=cam.K,
                T_world_cam=T,
                instance=inst,
            )
        )
    return frames


class BlockingFrames:
    """A ``FrameStream`` over pre-rendered frames: the next frame when the mapper asks for it (none
    dropped); their poses are in its ``ExternalPoses`` from the start."""

    name = "bench-frames"

    def __init__(self, K: Intrinsics, frames: list[Frame]) -> None:
        self.K, self._frames = K, frames
        self._poses = ExternalPoses(max_gap=1e9)
        for f in frames:
            assert f.T_world_cam is not None
            self._poses.push(PoseSample(timestamp=f.timestamp, T=f.T_world_cam))
        self.handed = 0

    def start(self) -> None:
        return None

    def wait_ready(self, stop: threading.Event | None = None) -> Intrinsics:
        return self.K

    def external_poses(self) -> ExternalPoses:
        return self._poses

    def frames(self, stop: threading.Event | None = None) -> Iterator[Frame]:
        for f in self._frames:
            if stop is not None and stop.is_set():
                return
            self.handed += 1
            yield f

    def close(self) -> None:
        return None


# -- stage timers ----------------------------------------------------------------------------------


class Stages:
    """Wall time per call of wrapped methods (any thread)."""

    def __init__(self) -> None:
        self.calls: dict[str, list[float]] = defaultdict(list)
        self.first: dict[str, float] = {}  # perf_counter at the first call's start / the last call's end
        self.last: dict[str, float] = {}
        self._lock = threading.Lock()
        self._undo: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, attr: str, name: str) -> None:
        fn = getattr(owner, attr)
        calls = self.calls[name]
        lock = self._lock

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                t1 = time.perf_counter()
                with lock:
                    calls.append(t1 - t0)
                    self.first.setdefault(name, t0)
                    self.last[name] = t1

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, fn))

    def restore(self) -> None:
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)
        self._undo.clear()

    def summary(self, frames: int) -> dict[str, dict[str, float]]:
        out = {}
        for name, xs in self.calls.items():
            if not xs:
                continue
            out[name] = {
                "calls": len(xs),
                "total_s": round(sum(xs), 3),
                "ms_per_frame": round(1000 * sum(xs) / max(1, frames), 2),
                "ms_per_call_p50": round(1000 * statistics.median(xs), 2),
                "ms_per_call_max": round(1000 * max(xs), 2),
            }
        return out


def instrument(st: Stages) -> None:
    from mapper._fusion import TSDFFusion
    from mapper._mapper import Mapper
    from mapper.semantics import GroundTruthSegmenter
    from mapper.semantics._publish import ScenePublisher
    from mapper.semantics._semantic_mapper import SemanticMapper

    st.wrap(TSDFFusion, "integrate", "fusion")
    st.wrap(Mapper, "ingest", "ingest")
    st.wrap(GroundTruthSegmenter, "segment", "segmentation")
    st.wrap(SemanticMapper, "add_frame", "add_frame")
    st.wrap(SemanticMapper, "_map_views", "surface_raycast")
    st.wrap(SemanticMapper, "_associate", "instances")
    st.wrap(SemanticMapper, "_place", "label_splats")
    st.wrap(SemanticMapper, "_refresh_quality", "quality_renders")
    st.wrap(SemanticMapper, "predict_frame", "quality_predict")
    st.wrap(Mapper, "scene_model", "publish.map_state")
    st.wrap(ScenePublisher, "maybe_publish", "publish.objects")


def profiled(prof: cProfile.Profile) -> Callable[[], None]:
    """Run ``run_live_mapping`` (the mapping thread's body) under ``prof``; returns the undo."""
    import mapper.semantics._live as live

    inner = live.run_live_mapping

    def run(*a: Any, **k: Any) -> Any:
        prof.enable()
        try:
            return inner(*a, **k)
        finally:
            prof.disable()

    live.run_live_mapping = run  # type: ignore[assignment]

    def undo() -> None:
        live.run_live_mapping = inner

    return undo


# -- the run ---------------------------------------------------------------------------------------


def final_objects(url: str, scene_id: str) -> list[dict[str, Any]]:
    store = open_store(url)
    try:
        if store.latest_version(scene_id) is None:
            return []
        m = store.latest(scene_id)
    finally:
        store.close()
    return [
        {
            "id": o.id,
            "label": o.label,
            "centroid": [round(float(c), 4) for c in o.centroid],
            "psnr_db": None if o.quality.psnr_db is None else round(o.quality.psnr_db, 3),
            "views": o.quality.views,
            "pixels": o.quality.pixels,
            "coverage": round(o.coverage, 4),
        }
        for o in m.active_objects
    ]


def compare(now: list[dict[str, Any]], old: list[dict[str, Any]]) -> dict[str, Any]:
    """Object-by-object differences (by id) of two runs' final objects."""
    a = {o["id"]: o for o in now}
    b = {o["id"]: o for o in old}
    dpsnr, dcen, labels = [], [], 0
    for i in a.keys() & b.keys():
        if a[i]["label"] != b[i]["label"]:
            labels += 1
        if a[i]["psnr_db"] is not None and b[i]["psnr_db"] is not None:
            dpsnr.append(abs(a[i]["psnr_db"] - b[i]["psnr_db"]))
        dcen.append(max(abs(x - y) for x, y in zip(a[i]["centroid"], b[i]["centroid"], strict=True)))
    return {
        "objects_now": len(a),
        "objects_old": len(b),
        "ids_only_now": sorted(a.keys() - b.keys()),
        "ids_only_old": sorted(b.keys() - a.keys()),
        "label_changes": labels,
        "psnr_abs_diff_max": round(max(dpsnr), 4) if dpsnr else None,
        "centroid_abs_diff_max_m": round(max(dcen), 5) if dcen else None,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--scene", default="living_room")
    p.add_argument("--rate", type=float, default=0.0, help="frames per wall second (0: as fast as taken)")
    p.add_argument("--profile", type=Path, default=None, help="cProfile the mapping thread into this file")
    p.add_argument("--compare", type=Path, default=None, help="an earlier run's JSON: diff its objects")
    p.add_argument("--label", default="", help="a note stored in the JSON (e.g. before / after)")
    p.add_argument(
        "--no-predict", action="store_true", help="quality_predict off (no rendering before fusion)"
    )
    p.add_argument("--voxel", type=float, default=0.02, help="the live mapper's TSDF voxel, metres")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "live_mapper.json")
    args = p.parse_args()

    load_start = load()
    layout = SceneLayout.model_validate_json(
        (ROOT / "eval_corpus" / "scenes" / args.scene / "layout.json").read_text()
    )
    cam = RobotCamera(layout)
    t0 = time.perf_counter()
    frames = render_frames(cam, args.frames, 0.5)
    render_s = time.perf_counter() - t0

    st = Stages()
    instrument(st)
    prof = cProfile.Profile() if args.profile else None
    undo = profiled(prof) if prof is not None else (lambda: None)
    try:
        if args.rate > 0:
            stream: Any = HostFrames(cam.K)
        else:
            stream = BlockingFrames(cam.K, frames)
        t1 = time.perf_counter()
        pm = ProjectMap(stream, layout, {}, quality_predict=not args.no_predict, voxel_m=args.voxel)
        if args.rate > 0:
            for f in frames:
                stream.add(f.color, f.depth, f.T_world_cam, f.instance)
                time.sleep(1.0 / args.rate)
            time.sleep(1.0)
        else:
            while pm.handle.thread.is_alive() and stream.handed < len(frames):
                time.sleep(0.05)
        result = pm.close()
        wall = time.perf_counter() - t1
        objs = final_objects(pm.url, "robot-live")
    finally:
        undo()
        st.restore()
    n = result["frames"] or 0
    # the frame loop alone: the first frame's ingest to the last frame's semantic integration (no start-up,
    # no finish(): its final re-rendering of every stale view, no final publish)
    loop_s = st.last.get("add_frame", 0.0) - st.first.get("ingest", 0.0)
    out: dict[str, Any] = {
        "label": args.label,
        "scene": args.scene,
        "frames_rendered": len(frames),
        "render_s": round(render_s, 2),
        "rate_hz": args.rate,
        "quality_predict": not args.no_predict,
        "frames_mapped": n,
        "dropped": len(frames) - n,
        "wall_s": round(wall, 2),
        "fps": round(n / wall, 3) if wall > 0 else None,
        "ms_per_frame": round(1000 * wall / max(1, n), 1),
        "loop_s": round(loop_s, 2),
        "loop_ms_per_frame": round(1000 * loop_s / max(1, n - 1), 1) if n > 1 else None,
        "loop_fps": round((n - 1) / loop_s, 3) if n > 1 and loop_s > 0 else None,
        "stages": st.summary(n),
        "live": result,
        "objects": objs,
        "load_start": load_start,
        "load_end": load(),
        "cpus": os.cpu_count(),
    }
    if prof is not None and args.profile is not None:
        args.profile.parent.mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(args.profile))
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(40)
        out["profile_top"] = s.getvalue().splitlines()[:70]
    if args.compare is not None and args.compare.is_file():
        out["compare"] = compare(objs, json.loads(args.compare.read_text()).get("objects", []))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    short = {k: v for k, v in out.items() if k not in ("objects", "profile_top")}
    print(json.dumps(short, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
