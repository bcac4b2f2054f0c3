"""The live agent-robot loop over one robot adapter: spoken navigation requests through ``/v1/ptt``,
each confirmed by an operator, driven by a robot peer (in-process simulator, a Nav2-like ROS 2 peer
process over DDS, or a VDA 5050 AGV simulator over MQTT).

    python bench/robot_loop.py --adapter sim|ros2|vda5050 --out out/robot_loop_sim.json [--time-scale 10]
        [--nav 30] [--reobs 20]

``--time-scale K``: the robot (simulator, ROS 2 peer, AGV) drives K times faster than real time; the
host's deadlines scale with it (their 10 s slack does not); the camera runs at 2 frames per real
second, so the map sees K times fewer frames per metre than a real robot's would.

On the synthetic living room (``eval_corpus/scenes/living_room``, its last version is also the
peer's map): ``--nav`` requests (two thirds "go to object N" over the scene's objects, one third
"go to the point X, Y" over random floor points), each sent as text to ``POST /v1/ptt`` on the real
app (ASGI, in process) as the operator; a staged proposal is accepted by two operators at once
(``POST /v1/proposals/{id}/accept`` from two threads) and the mission is followed to its end.

Then ``--reobs`` re-observation requests ("reinspect object N", the same way) on the measured objects
with the lowest quality. Every camera frame the robot takes is mapped by the project's live mapper
(``bench/_live_map.py``: ``mapper.semantics.run_live_mapping`` with ground-truth segmentation; quality =
the mapper's per-object PSNR, ``QualityTracker``, copied onto the benchmark scene): over ROS 2 the peer
renders and publishes the RGB-D its camera sees and ``mapper.ros2.Ros2Source`` takes it (``camera/*``
topics); the simulator and the VDA 5050 vehicle (VDA 5050 has no camera channel) are filmed by the same
renderer here, at the pose the robot reports, every 0.5 s and at every waypoint it reaches. The
reinspect mission's own before / after report (``mission_status``'s ``reinspect``) is what is counted.

Keys: ``nav_requests``, ``nav_proposed``, ``nav_arrived``, ``nav_refused_no_path``, ``nav_other``
(clarify / other refusals), ``failures`` (cause -> count), ``collisions`` (planned path segments
within the robot radius of a ground-truth obstacle footprint), ``trail_collisions`` (reported robot
positions within the radius less 2 cm of a footprint), ``duplicate_dispatch`` (missions beyond one per
accepted proposal), ``goal_latency_ms_p50`` (accept -> the robot acknowledges the goal),
``reobs_requests``, ``reobs_quality_rose`` (reinspect reports whose PSNR rose: the report's ``rose``, on
the same views before and after where the mapper published per-view scores, ``tools/_reinspect.py``, with
a measured gain), ``reobs_first_measured`` (reports that are a first measurement, no "before": ``first_measured``),
``reobs_psnr_gain_db_median`` (its ``gain_db``), ``reobs_rules`` (rule -> count: ``same_views`` /
``window``), ``reobs_window_psnr_rose`` / ``reobs_window_psnr_gain_db_median`` (the published pooled window
PSNR before vs after: different views), ``reobs_new_views_baseline`` / ``reobs_new_views_predicted`` (the
new views scored before by the mission's baseline, the map the live mapper froze when it saw the mission
start in the tools' agent state, / by their prediction), ``reobs_outcomes`` (report outcome / refusal ->
count), ``reobs``
(one row per request; a refused one carries the reply, ``refusal``, and the robot's pose then, ``robot``;
``views``: each view of the object's window after the mission with its PSNR before
and after, ``bench/reinspect_views.py``), ``store`` (the run's store, left in a temporary directory), ``live_map``
(the live mapper's frames, versions, objects, segmenter and, over ROS 2, ingest counters),
``time_scale``, ``wall_s``, ``load`` (1/5/15 min load average at the end; ``load_start`` at the start),
``voxel_m`` / ``gaussians`` (the live mapper's settings).

``--voxel`` (default 0.02 m): the live mapper's TSDF voxel. The per-object quality is the TSDF raycast's
PSNR on the object's views, and the living room's textures vary on a 3 cm scale: under a 4 cm voxel a
mission's close views re-average colours the far views then render worse, so a re-observation raises
the number less (back to back on sim, 2026-12-25 06:00 / 06:07 UTC: median +0.45 dB at 4 cm, +0.72 dB at
2 cm; docs/robots.md has the table); at load ~2 the mapper fuses about as many frames at 2 cm as at 4 cm
(381 vs 377 on sim, 24 vs 4 stream frames dropped). ``--gaussians``: the live mapper's Gaussians on
(a background optimiser beside the TSDF; the quality stays the TSDF's, see
``bench/robot_loop_gaussians.py`` for the quality rendered from them).

A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(Path(__file__).resolve().parent))  # bench/_live_map.py

from _live_map import HostFrames, ProjectMap, TruthFrames  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402
from reinspect_views import view_rows  # noqa: E402

from scene_model import SceneLayout, SceneModel, open_store  # noqa: E402
from server import ServerSettings, create_app  # noqa: E402
from tools import SearchConfig, ToolConfig, ToolContext  # noqa: E402
from tools._boxes import footprint_distance  # noqa: E402
from tools._context import SceneView  # noqa: E402
from tools._events import WallClock  # noqa: E402
from tools._planning import Footprint, path_collisions, pose_collisions  # noqa: E402
from tools._safety import obstacles  # noqa: E402
from tools._types import Pose2D  # noqa: E402
from tools.robots import AdapterGateway, GatewayConfig, RobotAdapter, SimAdapter  # noqa: E402
from tools.robots._camera import RobotCamera  # noqa: E402

OP = {"Authorization": "Bearer dev-operator"}


def _load(scene: str) -> list[SceneModel]:
    lines = (ROOT / "eval_corpus" / "scenes" / scene / "versions.jsonl").read_text().splitlines()
    return [SceneModel.model_validate_json(x) for x in lines if x.strip()]


def _spawn(module: str, *args: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _adapter(
    kind: str, layout: Path, last: SceneModel, scale: float, gt_layout: Path, camera_hz: float
) -> tuple[RobotAdapter, subprocess.Popen[bytes] | None, int | None]:
    r = last.robot
    start = Pose2D(x=r.position[0], y=r.position[1], yaw=r.yaw) if r else Pose2D(x=1.0, y=1.0, yaw=0.0)
    if kind == "sim":
        return SimAdapter(start, time_scale=scale), None, None
    if kind == "ros2":
        from tools.robots.ros2 import Ros2Adapter, Ros2Config

        dom = 30 + os.getpid() % 190
        proc = _spawn(
            "tools.robots.ros2_peer",
            "--scene",
            str(layout),
            "--domain-id",
            str(dom),
            "--time-scale",
            str(scale),
            "--layout",
            str(gt_layout),
            "--camera-hz",
            str(camera_hz),
        )
        return (
            Ros2Adapter(Ros2Config(domain_id=dom, connection_timeout_s=10.0, liveliness_lease_s=1.0)),
            proc,
            dom,
        )
    from tools.robots.vda5050 import VdaAdapter, VdaConfig

    serial = f"bench-{os.getpid()}"
    proc = _spawn(
        "tools.robots.vda5050_agv", "--scene", str(layout), "--serial", serial, "--time-scale", str(scale)
    )
    return VdaAdapter(VdaConfig(serial_number=serial, state_timeout_s=10.0)), proc, None


def _requests(last: SceneModel, tc: ToolConfig, n: int, rng: random.Random) -> list[str]:
    objs = sorted(last.active_objects, key=lambda o: o.id)
    n_obj = round(n * 2 / 3)
    picks = [rng.choice(objs) for _ in range(n_obj)]
    out = [f"go to object {o.id}" for o in picks]
    b = last.bounds.aabb
    r = tc.safety.robot_radius_m
    view = SceneView(last)
    obs = obstacles(view.scene, tc.safety)
    while len(out) < n:  # a floor point the operator marks: on the floor, not under furniture
        x, y = rng.uniform(b.min[0] + r, b.max[0] - r), rng.uniform(b.min[1] + r, b.max[1] - r)
        if all(footprint_distance(o.aabb, x, y) >= r for o in obs):
            out.append(f"go to the point {x:.2f}, {y:.2f}")
    rng.shuffle(out)
    return out


def _ros_frames(dom: int, cam: RobotCamera) -> TruthFrames:
    """The project's ROS 2 ingest (``mapper.ros2.Ros2Source``, what ``cogreal map ros2`` runs) on the
    peer's camera topics: colour, 32FC1 depth, CameraInfo and the camera's own ``PoseStamped`` (one stamp
    on all four); the ground-truth instance mask is added at the pose each frame is fused with."""
    from mapper.ros2 import Ros2IngestConfig, Ros2Source

    cfg = Ros2IngestConfig(
        domain_id=dom,
        node_name="bench_mapper",
        color_topic="camera/color/image_raw",
        depth_topic="camera/depth/image_raw",
        info_topic="camera/color/camera_info",
        pose_topic="camera/pose",
        pose_type="pose",
        wait_info_s=120.0,
    )
    return TruthFrames(Ros2Source(cfg), cam)


def _host_camera(
    gw: AdapterGateway, cam: RobotCamera, frames: HostFrames, stop: threading.Event, camera_hz: float
) -> threading.Thread:
    """The simulator's / the VDA 5050 vehicle's camera: the renderer at the pose the robot reports,
    ``camera_hz`` frames per second, and a key frame on reaching each waypoint (the mapper's queue keeps
    key frames; of the stream it keeps the newest, ``HostFrames``)."""
    snap = threading.Event()
    seen: dict[str, tuple[int, str]] = {}

    def updated(m: Any) -> None:
        was = seen.get(m.mission_id)
        seen[m.mission_id] = (m.waypoint_index, m.status)
        arrived = m.status == "arrived" and (was is None or was[1] != "arrived")
        if arrived or (was is not None and m.waypoint_index != was[0]):
            snap.set()  # a waypoint reached (the next one is now driven to) or the last one

    gw.on_update(updated)

    def loop() -> None:
        last = 0.0
        while not stop.is_set():
            key = snap.wait(0.02)
            if key or time.monotonic() - last >= 1.0 / camera_hz:
                snap.clear()
                last = time.monotonic()
                p = gw.pose()
                if p is not None:
                    color, depth, inst, T = cam.render(p.x, p.y, p.yaw)
                    frames.add(color, depth, T, inst, key=key)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    return t


TERMINAL = ("arrived", "failed", "timed_out", "cancelled")


def run(
    kind: str,
    scale: float,
    n: int,
    n_reobs: int,
    seed: int,
    scene: str,
    camera_hz: float = 2.0,
    voxel_m: float = 0.02,
    gaussians: bool = False,
    max_weight: float | None = None,
) -> dict[str, Any]:
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    scenes = _load(scene)
    last = scenes[-1]
    corpus = ROOT / "eval_corpus" / "scenes" / scene
    gt_layout = corpus / "layout.json"
    gt_of = {int(k): v for k, v in json.loads((corpus / "meta.json").read_text())["gt_of"].items()}
    tmp = Path(tempfile.mkdtemp(prefix="robot_loop_"))
    layout = tmp / "scene.json"
    layout.write_text(last.model_dump_json())
    store = open_store(f"sqlite:///{tmp / 'loop.db'}")
    for s in scenes:
        store.publish(s)
    tc = ToolConfig(scene_id=last.scene_id, search=SearchConfig(embeddings=False), reinspect_wait_s=60.0)
    adapter, proc, dom = _adapter(kind, layout, last, scale, gt_layout, camera_hz)
    adapter.start()
    gw = AdapterGateway(adapter, GatewayConfig(time_scale=scale))
    ctx = ToolContext(store, tc, robot=gw, clock=WallClock())
    view = SceneView(last)
    truth = [
        Footprint(o.id, o.label, o.aabb.min[0], o.aabb.min[1], o.aabb.max[0], o.aabb.max[1])
        for o in obstacles(view.scene, tc.safety)
    ]
    bb = last.bounds.aabb
    bounds = (bb.min[0], bb.min[1], bb.max[0], bb.max[1])
    radius = tc.safety.robot_radius_m
    cam = RobotCamera(SceneLayout.model_validate_json(gt_layout.read_text()))
    live: ProjectMap | None = None
    live_stats: dict[str, Any] = {}
    out: dict[str, Any] = {
        "adapter": kind,
        "time_scale": scale,
        "scene": scene,
        "seed": seed,
        "camera_hz": camera_hz,
        "voxel_m": voxel_m,
        "gaussians": gaussians,
        "max_weight": max_weight,
    }
    trails: list[list[tuple[float, float]]] = []
    stop = threading.Event()
    current: list[tuple[float, float]] = []

    def sample() -> None:
        while not stop.is_set():
            p = gw.pose()
            if p is not None and (not current or current[-1] != (p.x, p.y)):
                current.append((p.x, p.y))
            time.sleep(0.01)

    counts = {"proposed": 0, "arrived": 0, "no_path": 0, "other": 0}
    failures: dict[str, int] = {}
    collisions = 0
    trail_collisions = 0
    reobs: list[dict[str, Any]] = []
    reobs_outcomes: dict[str, int] = {}
    refusals: list[str] = []  # the reply of each refused request

    def request(c: TestClient, text: str) -> tuple[str, Any]:
        """Say ``text``; accept its proposal as two operators at once; follow the mission to its end.
        ("refused:<policy>" | "other", None) or ("mission", MissionInfo)."""
        nonlocal collisions, trail_collisions
        r = c.post("/v1/ptt", json={"transcript": text, "session_id": "bench"}, headers=OP).json()
        d = r.get("decision", {})
        prop = r.get("proposal")
        if prop is None or prop.get("status") != "pending":
            pol = d.get("policy") if d.get("kind") == "refuse" else None
            gate_pol = ((r.get("gate") or {}).get("refuse") or {}).get("policy")
            if os.environ.get("ROBOT_LOOP_DEBUG"):
                print(text, "->", d, r.get("error"), r.get("reply", "")[:160], file=sys.stderr)
            refusals.append(str(r.get("reply") or d.get("reason") or "")[:400])  # why, for the row
            return ("refused:no_path" if "no_path" in (pol, gate_pol) else "other"), None
        pid = prop["proposal_id"]
        got: list[dict[str, Any]] = []
        current.clear()

        def accept() -> None:
            got.append(c.post(f"/v1/proposals/{pid}/accept", headers=OP).json())

        ts = [threading.Thread(target=accept) for _ in range(2)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        p = ctx.proposals.get(pid)
        if p.status != "accepted" or p.mission_id is None:
            return "other", None
        pts: list[tuple[float, float]] = []
        for w in gw.mission(p.mission_id).waypoints:
            pts += [(v.x, v.y) for v in w.path] + [(w.pose.x, w.pose.y)]
        deadline = time.monotonic() + 120
        while gw.mission(p.mission_id).status not in TERMINAL and time.monotonic() < deadline:
            time.sleep(0.01)
        m = gw.mission(p.mission_id)
        trail = list(current)
        trails.append(trail)
        if pts:
            first = trail[0] if trail else pts[0]
            # a robot standing inside the inflation first leaves it (the planner's escape)
            inside = any(footprint_distance(f.aabb, first[0], first[1]) < radius for f in truth)
            hit = path_collisions([first, *pts], truth, bounds, radius - 1e-6, skip_first=inside)
            collisions += hit
            if hit and os.environ.get("ROBOT_LOOP_DEBUG"):
                print("collision on", text, [first, *pts], file=sys.stderr)
        esc = 0
        while esc < len(trail) and any(
            footprint_distance(f.aabb, trail[esc][0], trail[esc][1]) < radius - 0.02 for f in truth
        ):
            esc += 1  # the escape from a start inside the inflation
        trail_collisions += pose_collisions(trail[esc:], truth, bounds, radius - 0.02)
        return "mission", m

    try:
        end = time.monotonic() + 60
        while not adapter.connected() and time.monotonic() < end:
            time.sleep(0.05)
        if not adapter.connected():
            raise RuntimeError(f"the {kind} peer never connected")
        # the mapper holds a baseline of its map per running reinspect mission, read from the tools' agent
        # state (the store's agent tables in a deployment; here the tool context's, in process)
        watch: dict[str, Any] = {
            "missions": ctx.state,
            "missions_scene": last.scene_id,
            "voxel_m": voxel_m,
            "gaussians": gaussians,
            "max_weight": max_weight,
        }
        if dom is not None:
            live = ProjectMap(_ros_frames(dom, cam), cam.layout, gt_of, **watch)
        else:
            host = HostFrames(cam.K, stream_keep=1)
            live = ProjectMap(host, cam.layout, gt_of, **watch)
            _host_camera(gw, cam, host, stop, camera_hz)
        live.reset(store, last.scene_id)
        app = create_app(ServerSettings(tools=tc, tick_s=0.01), ctx=ctx)
        threading.Thread(target=sample, daemon=True).start()
        with TestClient(app, base_url="http://127.0.0.1:8765") as c:
            for text in _requests(last, tc, n, random.Random(seed)):
                what, m = request(c, text)
                if what == "mission":
                    counts["proposed"] += 1
                    if m.status == "arrived":
                        counts["arrived"] += 1
                    else:
                        failures[m.cause or m.status] = failures.get(m.cause or m.status, 0) + 1
                else:
                    counts["no_path" if what == "refused:no_path" else "other"] += 1
            nav_s = time.perf_counter() - t_start
            # the project mapper's quality of every object it has seen, after the frames of the nav phase
            if not live.wait_version(time.monotonic() + 1.0, 60.0):
                raise RuntimeError("the live mapper published no version after the navigation phase")
            live.sync(store, last.scene_id)
            ranked = sorted(
                (o.quality.psnr_db, o.id)
                for o in store.latest(last.scene_id).active_objects
                if gt_of.get(o.id) is not None and o.quality.psnr_db is not None
            )
            targets = [sid for _, sid in ranked][:n_reobs]
            for sid in targets:
                t_before = time.monotonic()
                live.wait_fused(time.time(), 10.0)  # "before" is the map of every frame so far
                live.sync(store, last.scene_id)
                before_wait = round(time.monotonic() - t_before, 2)
                what, m = request(c, f"reinspect object {sid}")
                row: dict[str, Any] = {"object_id": sid, "request": what, "before_wait_s": before_wait}
                if what != "mission":
                    row["refusal"] = refusals[-1] if refusals else None
                    p = gw.pose()
                    row["robot"] = None if p is None else [round(p.x, 3), round(p.y, 3), round(p.yaw, 3)]
                    reobs_outcomes[what] = reobs_outcomes.get(what, 0) + 1
                    reobs.append(row)
                    continue
                row["mission"] = m.status if m.cause is None else f"{m.status}:{m.cause}"
                row["mission_s"] = round(m.updated_at - m.started_at, 2)
                rep = None
                ended = time.monotonic()
                end = ended + tc.reinspect_wait_s + 15  # the report's own verdict comes first
                while time.monotonic() < end:  # the live mapper publishes every second while it fuses
                    rep = ctx.reinspect.report(m.mission_id)
                    if rep is not None and rep.outcome != "awaiting_views":
                        break
                    live.sync(store, last.scene_id)
                    time.sleep(0.05)
                row["verdict_s"] = round(time.monotonic() - ended, 2)  # mission end -> the report's verdict
                if rep is not None:
                    t = rep.targets[0] if rep.targets else None
                    row.update({"outcome": rep.outcome, "cause": rep.cause, "after_rule": rep.after_rule})
                    row["standoffs_m"] = [w.standoff_m for w in m.waypoints]
                    if t is not None:
                        row.update(
                            {
                                "psnr_before_db": t.psnr_before_db,
                                "psnr_after_db": t.psnr_after_db,
                                "coverage_before": t.coverage_before,
                                "coverage_after": t.coverage_after,
                                "rule": t.rule,
                                "psnr_same_views_before_db": t.psnr_same_views_before_db,
                                "psnr_same_views_after_db": t.psnr_same_views_after_db,
                                "same_views": t.same_views,
                                "new_views": t.new_views,
                                "new_views_unpredicted": t.new_views_unpredicted,
                                "new_views_baseline": t.new_views_baseline,
                                "new_views_predicted": t.new_views_predicted,
                                "views_before": t.views_before,
                                "views_after": t.views_after,
                                "gain_db": None if t.gain_db is None else round(t.gain_db, 3),
                                "rose": t.rose,
                                "first_measured": t.first_measured,
                                "window_gain_db": None
                                if t.window_gain_db is None
                                else round(t.window_gain_db, 3),
                                "window_rose": t.window_rose,
                                "version_before": t.version_before,
                                "version_after": t.version_after,
                            }
                        )
                        if t.version_after is not None:  # each view's before / after (same-views rule)
                            b = store.at_version(t.version_before, last.scene_id).object(sid)
                            a = store.at_version(t.version_after, last.scene_id).object(sid)
                            if b is not None and a is not None:
                                row["views"] = view_rows(b.quality, a.quality, m.proposal_id)
                key = row.get("outcome", "no_report")
                reobs_outcomes[key] = reobs_outcomes.get(key, 0) + 1
                reobs.append(row)
    finally:
        stop.set()
        adapter.close()
        if live is not None:
            live_stats = live.close()
        if proc is not None:
            proc.kill()
            proc.wait(5)
        store.close()
    missions = gw.missions()
    per_prop: dict[str, int] = {}
    for m in missions:
        per_prop[m.proposal_id] = per_prop.get(m.proposal_id, 0) + 1
    lat = sorted(gw.ack_latencies_s)
    gains = [r["gain_db"] for r in reobs if r.get("gain_db") is not None]
    wgains = [r["window_gain_db"] for r in reobs if r.get("window_gain_db") is not None]
    rules: dict[str, int] = {}
    for r in reobs:
        if r.get("rule") is not None:
            rules[r["rule"]] = rules.get(r["rule"], 0) + 1
    verdicts = [r["verdict_s"] for r in reobs if "verdict_s" in r]
    out.update(
        {
            "nav_requests": n,
            "nav_proposed": counts["proposed"],
            "nav_arrived": counts["arrived"],
            "nav_refused_no_path": counts["no_path"],
            "nav_other": counts["other"],
            "failures": failures,
            "reobs_requests": len(targets),
            # a target with no "before" (its live instance gone at the start, back after) is the report's
            # ``first_measured``, counted apart: its ``rose`` is None (it was True before 47d4751)
            "reobs_quality_rose": sum(1 for r in reobs if r.get("rose") is True),
            "reobs_first_measured": sum(1 for r in reobs if r.get("first_measured") is True),
            "reobs_psnr_gain_db_median": round(statistics.median(gains), 3) if gains else None,
            "reobs_rules": rules,
            "reobs_window_psnr_rose": sum(1 for r in reobs if r.get("window_rose") is True),
            # the new views' "before": the mission's baseline (the map as the mission started) / a prediction
            "reobs_new_views_baseline": sum(r.get("new_views_baseline") or 0 for r in reobs),
            "reobs_new_views_predicted": sum(r.get("new_views_predicted") or 0 for r in reobs),
            "reobs_window_psnr_gain_db_median": round(statistics.median(wgains), 3) if wgains else None,
            "reobs_outcomes": reobs_outcomes,
            "reobs_missions_measured": sum(1 for r in reobs if r.get("outcome") == "measured"),
            "reobs_verdict_s_median": round(statistics.median(verdicts), 2) if verdicts else None,
            "collisions": collisions,
            "trail_collisions": trail_collisions,
            "duplicate_dispatch": sum(v - 1 for v in per_prop.values()),
            "duplicate_accepts_refused": gw.duplicate_dispatch_refused,
            "goals_sent": gw.goals_sent,
            "goal_latency_ms_p50": round(statistics.median(lat) * 1000, 2) if lat else None,
            "goal_latency_ms_max": round(lat[-1] * 1000, 2) if lat else None,
            "adapter_stats": adapter.stats().model_dump(),
            "live_map": live_stats,
            "nav_phase_s": round(nav_s, 1),
            "wall_s": round(time.perf_counter() - t_start, 1),
            "store": str(tmp / "loop.db"),
            "load_start": load_start,
            "load": os.getloadavg(),
            "reobs": reobs,
        }
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--adapter", choices=["sim", "ros2", "vda5050"], default="sim")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--time-scale", type=float, default=10.0)
    ap.add_argument("--nav", type=int, default=30)
    ap.add_argument("--reobs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", default="living_room")
    ap.add_argument("--camera-hz", type=float, default=2.0, help="robot camera frames per real second")
    ap.add_argument(
        "--voxel", type=float, default=0.02, help="the live mapper's TSDF voxel, metres (see the docstring)"
    )
    ap.add_argument("--gaussians", action="store_true", help="the live mapper's Gaussians on")
    ap.add_argument(
        "--max-weight",
        type=float,
        default=None,
        help="the live mapper's TSDF weight cap (FusionConfig.max_weight)",
    )
    a = ap.parse_args()
    res = run(
        a.adapter,
        a.time_scale,
        a.nav,
        a.reobs,
        a.seed,
        a.scene,
        a.camera_hz,
        a.voxel,
        a.gaussians,
        a.max_weight,
    )
    text = json.dumps(res, indent=2)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
