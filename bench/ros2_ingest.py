"""Live RGB-D ingest over ROS 2 vs offline, on the ICL micro sequence (docs/robots.md "Live RGB-D from ROS 2").

``python bench/ros2_ingest.py [--frames N] [--rate 30] [--out out/ros2_ingest.json] [--gaussians]``

1. live: ``python -m mapper.ros2.replay`` plays 45 frames (warm-up: the mapper builds its segmenter and
   TSDF on the first CameraInfo), then the sequence at ``--rate`` Hz (sensor-data QoS, 16UC1 depth,
   PoseStamped) while ``cogreal map ros2`` (another process) maps it; reported for the whole run: what
   arrived, was paired, reached the mapper, the drop counters; for the measured pass: frames handed to the
   mapper and fused, and frames per second handed to it (first to last);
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
    cmd += ["--pose", "camera_pose", "--pose-type", "pose", "--idle-timeout", "40", "--wait-info", "120"]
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
    rep += ["--qos", args.qos, "--pose-topic", "camera_pose"]
    # warm-up: the mapper builds its segmenter and TSDF once the first CameraInfo is in; not measured
    w = subprocess.run(
        [*rep, "--frames", "45"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    if w.returncode != 0:
        mapper.kill()
        raise SystemExit(f"warm-up replay failed: {w.stdout[-2000:]}")
    time.sleep(5.0)
    rep += ["--log", str(out / "published.jsonl")] + (["--frames", str(args.frames)] if args.frames else [])
    load0 = load()
    r = subprocess.run(rep, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        mapper.kill()
        raise SystemExit(f"replay failed: {r.stdout[-2000:]} {r.stderr[-2000:]}")
    load1 = load()
    _, err = mapper.communicate(timeout=900)
    if mapper.returncode != 0:
        raise SystemExit(f"the mapper failed: {err[-3000:]}")
    m = json.loads((out / "metrics.json").read_text())
    ing = m["ingest"]
    first = min(json.loads(x)["stamp_ns"] for x in (out / "published.jsonl").read_text().splitlines())
    rows = [ln.split(",") for ln in (out / "frames.csv").read_text().splitlines()[1:]]
    meas = [(float(t), float(h)) for _, t, ns, h in rows if int(ns) >= first]  # the measured pass
    fused = {round(float(ln.split()[0]), 6) for ln in (out / "trajectory.txt").read_text().splitlines()}
    span = meas[-1][1] - meas[0][1] if len(meas) > 1 else 0.0
    return {
        "measured_pass": {
            "frames_to_mapper": len(meas),
            "frames_fused": sum(1 for t, _ in meas if round(t, 6) in fused),
            "ingest_fps": round((len(meas) - 1) / span, 3) if span > 0 else None,
            "load_before": load0,
            "load_after": load1,
        },
        "published": json.loads(r.stdout.strip().splitlines()[-1]),
        "received": ing["received"],
        "bad": ing["bad"],
        "pairs": ing["pairs"],
        "frames_to_mapper": ing["frames_out"],
        "frames_fused": m["frames_fused"],
        "dropped_busy": ing["dropped_busy"],
        "pose_late": ing["pose_late"],
        "ingest_fps_whole_run": ing["frames_out_fps"],
        "objects": m["objects"],
        "versions": len(m["versions"]),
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
