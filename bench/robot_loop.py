"""The live agent-robot loop over one robot adapter: spoken navigation requests through ``/v1/ptt``,
each confirmed by an operator, driven by a robot peer (in-process simulator, a Nav2-like ROS 2 peer
process over DDS, or a VDA 5050 AGV simulator over MQTT).

    python bench/robot_loop.py --adapter sim|ros2|vda5050 --out out/robot_loop_sim.json [--time-scale 10]

On the synthetic living room (``eval_corpus/scenes/living_room``, its last version is also the
peer's map): ``--nav`` requests (two thirds "go to object N" over the scene's objects, one third
"go to the point X, Y" over random floor points), each sent as text to ``POST /v1/ptt`` on the real
app (ASGI, in process) as the operator; a staged proposal is accepted by two operators at once
(``POST /v1/proposals/{id}/accept`` from two threads) and the mission is followed to its end.

Keys: ``nav_requests``, ``nav_proposed``, ``nav_arrived``, ``nav_refused_no_path``, ``nav_other``
(clarify / other refusals), ``failures`` (cause -> count), ``collisions`` (planned path segments
within the robot radius of a ground-truth obstacle footprint), ``trail_collisions`` (reported robot
positions within the radius less 2 cm of a footprint), ``duplicate_dispatch`` (missions beyond one per
accepted proposal), ``goal_latency_ms_p50`` (accept -> the robot acknowledges the goal), ``time_scale``,
``wall_s``, ``load``. ``reobs_*`` are null: the peers do not render RGB-D yet and the mapper has no
ROS 2 ingest, so re-observation cannot be measured here (see docs/robots.md).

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

from fastapi.testclient import TestClient  # noqa: E402

from scene_model import SceneModel, open_store  # noqa: E402
from server import ServerSettings, create_app  # noqa: E402
from tools import SearchConfig, ToolConfig, ToolContext  # noqa: E402
from tools._boxes import footprint_distance  # noqa: E402
from tools._context import SceneView  # noqa: E402
from tools._events import WallClock  # noqa: E402
from tools._planning import Footprint, path_collisions, pose_collisions  # noqa: E402
from tools._safety import obstacles  # noqa: E402
from tools._types import Pose2D  # noqa: E402
from tools.robots import AdapterGateway, GatewayConfig, RobotAdapter, SimAdapter  # noqa: E402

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
    kind: str, layout: Path, last: SceneModel, scale: float
) -> tuple[RobotAdapter, subprocess.Popen[bytes] | None]:
    r = last.robot
    start = Pose2D(x=r.position[0], y=r.position[1], yaw=r.yaw) if r else Pose2D(x=1.0, y=1.0, yaw=0.0)
    if kind == "sim":
        return SimAdapter(start, time_scale=scale), None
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
        )
        return Ros2Adapter(Ros2Config(domain_id=dom, connection_timeout_s=3.0)), proc
    from tools.robots.vda5050 import VdaAdapter, VdaConfig

    serial = f"bench-{os.getpid()}"
    proc = _spawn(
        "tools.robots.vda5050_agv", "--scene", str(layout), "--serial", serial, "--time-scale", str(scale)
    )
    return VdaAdapter(VdaConfig(serial_number=serial, state_timeout_s=3.0)), proc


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


def run(kind: str, scale: float, n: int, seed: int, scene: str) -> dict[str, Any]:
    t_start = time.perf_counter()
    scenes = _load(scene)
    last = scenes[-1]
    tmp = Path(tempfile.mkdtemp(prefix="robot_loop_"))
    layout = tmp / "layout.json"
    layout.write_text(last.model_dump_json())
    store = open_store(f"sqlite:///{tmp / 'loop.db'}")
    for s in scenes:
        store.publish(s)
    tc = ToolConfig(scene_id=last.scene_id, search=SearchConfig(embeddings=False))
    adapter, proc = _adapter(kind, layout, last, scale)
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
    out: dict[str, Any] = {"adapter": kind, "time_scale": scale, "scene": scene, "seed": seed}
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
    proposals: list[str] = []
    try:
        end = time.monotonic() + 60
        while not adapter.connected() and time.monotonic() < end:
            time.sleep(0.05)
        if not adapter.connected():
            raise RuntimeError(f"the {kind} peer never connected")
        app = create_app(ServerSettings(tools=tc, tick_s=0.01), ctx=ctx)
        threading.Thread(target=sample, daemon=True).start()
        with TestClient(app, base_url="http://127.0.0.1:8765") as c:
            for text in _requests(last, tc, n, random.Random(seed)):
                r = c.post("/v1/ptt", json={"transcript": text, "session_id": "bench"}, headers=OP).json()
                d = r.get("decision", {})
                prop = r.get("proposal")
                if prop is None or prop.get("status") != "pending":
                    pol = d.get("policy") if d.get("kind") == "refuse" else None
                    gate_pol = ((r.get("gate") or {}).get("refuse") or {}).get("policy")
                    counts["no_path" if "no_path" in (pol, gate_pol) else "other"] += 1
                    if os.environ.get("ROBOT_LOOP_DEBUG"):
                        print(text, "->", d, r.get("error"), r.get("reply", "")[:160], file=sys.stderr)
                    continue
                counts["proposed"] += 1
                pid = prop["proposal_id"]
                proposals.append(pid)
                got: list[dict[str, Any]] = []
                current.clear()

                def accept(pid: str = pid, got: list[dict[str, Any]] = got) -> None:
                    got.append(c.post(f"/v1/proposals/{pid}/accept", headers=OP).json())

                ts = [threading.Thread(target=accept) for _ in range(2)]
                for t in ts:
                    t.start()
                for t in ts:
                    t.join()
                p = ctx.proposals.get(pid)
                if p.status != "accepted" or p.mission_id is None:
                    counts["other"] += 1
                    continue
                pts: list[tuple[float, float]] = []
                start_pose = gw.mission(p.mission_id).waypoints
                for w in start_pose:
                    pts += [(v.x, v.y) for v in w.path] + [(w.pose.x, w.pose.y)]
                deadline = time.monotonic() + 120
                while gw.mission(p.mission_id).status not in ("arrived", "failed", "timed_out", "cancelled"):
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.01)
                m = gw.mission(p.mission_id)
                if m.status == "arrived":
                    counts["arrived"] += 1
                else:
                    failures[m.cause or m.status] = failures.get(m.cause or m.status, 0) + 1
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
    finally:
        stop.set()
        adapter.close()
        if proc is not None:
            proc.kill()
            proc.wait(5)
        store.close()
    missions = gw.missions()
    per_prop: dict[str, int] = {}
    for m in missions:
        per_prop[m.proposal_id] = per_prop.get(m.proposal_id, 0) + 1
    lat = sorted(gw.ack_latencies_s)
    out.update(
        {
            "nav_requests": n,
            "nav_proposed": counts["proposed"],
            "nav_arrived": counts["arrived"],
            "nav_refused_no_path": counts["no_path"],
            "nav_other": counts["other"],
            "failures": failures,
            "reobs_requests": None,
            "reobs_quality_rose": None,
            "reobs_psnr_gain_db_median": None,
            "collisions": collisions,
            "trail_collisions": trail_collisions,
            "duplicate_dispatch": sum(v - 1 for v in per_prop.values()),
            "duplicate_accepts_refused": gw.duplicate_dispatch_refused,
            "goals_sent": gw.goals_sent,
            "goal_latency_ms_p50": round(statistics.median(lat) * 1000, 2) if lat else None,
            "goal_latency_ms_max": round(lat[-1] * 1000, 2) if lat else None,
            "adapter_stats": adapter.stats().model_dump(),
            "wall_s": round(time.perf_counter() - t_start, 1),
            "load": os.getloadavg(),
        }
    )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--adapter", choices=["sim", "ros2", "vda5050"], default="sim")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--time-scale", type=float, default=10.0)
    ap.add_argument("--nav", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", default="living_room")
    a = ap.parse_args()
    res = run(a.adapter, a.time_scale, a.nav, a.seed, a.scene)
    text = json.dumps(res, indent=2)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
