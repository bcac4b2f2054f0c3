"""Live RGB-D ingest over ROS 2 vs offline, on the ICL micro sequence (docs/robots.md "Live RGB-D from ROS 2").

``python bench/ros2_ingest.py [--frames N] [--rate 30] [--out out/ros2_ingest.json] [--gaussians]``

1. live: ``python -m mapper.ros2.replay`` plays the sequence at ``--rate`` Hz (sensor-data QoS, 16UC1
   depth, PoseStamped) while ``cogreal map ros2`` (another process) maps it; reported: what arrived, was
   paired, reached the mapper and was fused, the drop counters, and frames per second handed to the
   mapper (first to last frame);
2. offline: the same live loop (``run_live_mapping``, same config) over the same frames read from disk,
   as fast as it goes.
Prints one JSON object and writes it to ``--out``, with the load average before and after each part.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ICL = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def live(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    dom = str(args.domain_id)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [sys.executable, "-m", "server.cli", "map", "ros2", "--ros-domain-id", dom, "--out", str(out)]
    cmd += ["--pose", "camera_pose", "--pose-type", "pose", "--idle-timeout", "8", "--wait-info", "120"]
    cmd += ["--qos", args.qos, "--frame-queue", str(args.frame_queue)]
    if not args.gaussians:
        cmd.append("--no-gaussians")
    mapper = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert mapper.stderr is not None
    line = ""
    while "cogreal map ros2:" not in line:
        if mapper.poll() is not None:
            raise SystemExit(f"the mapper did not start: {mapper.stderr.read()[-2000:]}")
        line = mapper.stderr.readline()
    rep = [
        sys.executable,
        "-m",
        "mapper.ros2.replay",
        str(args.data),
        "--domain-id",
        dom,
        "--rate",
        str(args.rate),
    ]
    rep += ["--qos", args.qos, "--pose-topic", "camera_pose", "--log", str(out / "published.jsonl")]
    if args.frames:
        rep += ["--frames", str(args.frames)]
    load0 = load()
    r = subprocess.run(rep, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        mapper.kill()
        raise SystemExit(f"replay failed: {r.stdout[-2000:]} {r.stderr[-2000:]}")
    _, err = mapper.communicate(timeout=900)
    if mapper.returncode != 0:
        raise SystemExit(f"the mapper failed: {err[-3000:]}")
    m = json.loads((out / "metrics.json").read_text())
    ing = m["ingest"]
    return {
        "published": json.loads(r.stdout.strip().splitlines()[-1]),
        "received": ing["received"],
        "bad": ing["bad"],
        "pairs": ing["pairs"],
        "frames_to_mapper": ing["frames_out"],
        "frames_fused": m["frames_fused"],
        "dropped_busy": ing["dropped_busy"],
        "pose_late": ing["pose_late"],
        "ingest_fps": ing["frames_out_fps"],
        "objects": m["objects"],
        "versions": len(m["versions"]),
        "load_before": load0,
        "load_after": load(),
    }


def offline(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT))
    from mapper.datasets import open_dataset
    from mapper.semantics import LiveConfig, SemanticsConfig, run_live_mapping

    load0 = load()
    ds = open_dataset(str(args.data))
    cfg = LiveConfig(
        pace=None,
        max_frames=args.frames,
        gaussians=args.gaussians,
        semantics=SemanticsConfig(background_integration=True),
        mapper_overrides={"pose": {"source": "external"}},
    )
    t0 = time.perf_counter()
    res = run_live_mapping(ds, f"sqlite:///{out / 'offline.db'}", config=cfg)
    wall = time.perf_counter() - t0
    return {
        "frames_fused": res.frames,
        "ingest_fps": round(res.fps, 3),
        "wall_s": round(wall, 2),
        "objects": res.objects,
        "load_before": load0,
        "load_after": load(),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--data", type=Path, default=ICL)
    p.add_argument("--frames", type=int, default=None, help="default: the whole sequence (211)")
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--qos", choices=["sensor", "reliable"], default="sensor")
    p.add_argument("--frame-queue", type=int, default=4)
    p.add_argument(
        "--gaussians", action="store_true", help="run the Gaussians too (default: geometry + semantics)"
    )
    p.add_argument("--domain-id", type=int, default=219 + 13)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "ros2_ingest.json")
    args = p.parse_args()
    if not args.data.is_dir():
        raise SystemExit(f"{args.data} is absent")
    work = args.out.parent / "ros2_ingest"
    (work / "live").mkdir(parents=True, exist_ok=True)
    result = {
        "data": args.data.name,
        "rate_hz": args.rate,
        "qos": args.qos,
        "frame_queue": args.frame_queue,
        "gaussians": args.gaussians,
        "live": live(args, work / "live"),
        "offline": offline(args, work),
        "cpus": os.cpu_count(),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
