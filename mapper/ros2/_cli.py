"""``cogreal map ros2 --color TOPIC --depth TOPIC --info TOPIC --pose TOPIC [--out DIR]``: map the robot's
live RGB-D over ROS 2, publishing Scene Model versions into ``--db`` as it goes (the same loop as
``cogreal demo``), until Ctrl-C / SIGTERM, ``--idle-timeout`` or ``--max-frames``. With ``--out`` it also
writes ``mesh.ply``, ``trajectory.txt`` (TUM), ``frames.csv`` (every frame handed to the
mapper, with when, in seconds after the first) and
``metrics.json`` (frame rate, the ingest's counters)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from .._beacon import IngestBeacon
from .._errors import ConfigError, MapperError
from ._config import QoSConfig, Ros2IngestConfig
from ._source import Ros2Source


def add_arguments(parser: argparse.ArgumentParser, *, for_demo: bool = False) -> None:
    """The ROS 2 ingest flags (``cogreal map ros2`` and ``cogreal demo --ros2``)."""
    d = Ros2IngestConfig()
    g = parser.add_argument_group(
        "ROS 2 RGB-D ingest" + (" (with --ros2)" if for_demo else " (dataset 'ros2')")
    )
    g.add_argument("--color", default=d.color_topic, help=f"colour Image topic (default {d.color_topic})")
    g.add_argument(
        "--depth", default=d.depth_topic, help="depth Image topic, registered to the colour camera"
    )
    g.add_argument("--info", default=d.info_topic, help="the colour camera's CameraInfo topic")
    g.add_argument("--pose", default=d.pose_topic, help=f"pose topic (default {d.pose_topic})")
    g.add_argument("--pose-type", choices=["amcl", "odom", "pose", "tracker"], default=d.pose_type)
    g.add_argument("--ros-domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the env's)")
    g.add_argument("--ros-namespace", default="", help="namespace the relative topic names resolve in")
    g.add_argument(
        "--qos", choices=["sensor", "reliable"], default="sensor", help="images/info: sensor-data best effort"
    )
    g.add_argument("--qos-depth", type=int, default=d.image_qos.depth, help="subscription history depth")
    g.add_argument("--slop", type=float, default=d.slop_s, help="colour/depth pairing tolerance, s")
    g.add_argument("--match-queue", type=int, default=d.queue_size, help="unpaired messages kept per stream")
    g.add_argument("--frame-queue", type=int, default=d.frame_queue, help="frames waiting for the mapper")
    g.add_argument(
        "--pose-wait", type=float, default=d.pose_wait_s, help="a frame waits this long for its pose"
    )
    g.add_argument("--map-frame", default=d.map_frame)
    g.add_argument("--odom-frame", default=d.odom_frame)
    g.add_argument("--camera-frame", default=None, help="required image frame_id (default: any)")
    g.add_argument(
        "--base-cam",
        type=float,
        nargs=7,
        default=None,
        metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
        help="the camera optical frame in the pose's child frame (default: identity)",
    )
    g.add_argument(
        "--wait-info", type=float, default=d.wait_info_s, help="give up without CameraInfo after, s"
    )
    g.add_argument("--idle-timeout", type=float, default=None, help="stop after this long without a frame, s")
    if not for_demo:
        g.add_argument("--db", default=None, help="store URL (default: sqlite:///OUT/scene.db)")
        g.add_argument(
            "--segmenter",
            choices=["auto", "learned", "none"],
            default="auto",
            help="auto: learned if installed",
        )
        g.add_argument(
            "--semantic-sync",
            action="store_true",
            help="wait for each due segmentation (deterministic, blocks the mapper; tests)",
        )
        g.add_argument(
            "--ingest-beacon",
            type=Path,
            default=None,
            help="light an ingest beacon at this path while a frame is mapped (give `cogreal serve "
            "--ingest-beacon` the same path: the remote-stereo eyes then render between frames)",
        )


def ingest_config(args: argparse.Namespace) -> Ros2IngestConfig:
    from .._geometry import pose_from_tq

    img = (
        QoSConfig(reliability="reliable", depth=args.qos_depth)
        if args.qos == "reliable"
        else QoSConfig(depth=args.qos_depth)
    )
    over: dict[str, Any] = {}
    if args.base_cam is not None:
        import numpy as np

        v = args.base_cam
        if not all(math.isfinite(x) for x in v):
            raise ConfigError("--base-cam", "must be 7 finite numbers")
        q = np.array(v[3:])
        if not 0.5 < float(np.linalg.norm(q)) < 2.0:
            raise ConfigError("--base-cam", "the quaternion's norm must be about 1")
        T = pose_from_tq(np.array(v[:3]), q / np.linalg.norm(q))
        over["T_base_cam"] = tuple(tuple(float(x) for x in row) for row in T)
    try:
        return Ros2IngestConfig(
            domain_id=args.ros_domain_id,
            namespace=args.ros_namespace,
            color_topic=args.color,
            depth_topic=args.depth,
            info_topic=args.info,
            pose_topic=args.pose,
            pose_type=args.pose_type,
            image_qos=img,
            info_qos=img,
            slop_s=args.slop,
            queue_size=args.match_queue,
            frame_queue=args.frame_queue,
            pose_wait_s=args.pose_wait,
            map_frame=args.map_frame,
            odom_frame=args.odom_frame,
            camera_frame=args.camera_frame,
            wait_info_s=args.wait_info,
            idle_timeout_s=args.idle_timeout,
            time_offset_s=getattr(args, "time_offset", None) or 0.0,
            **over,
        )
    except ValueError as exc:  # pydantic: a typed error naming the flag's field
        raise ConfigError("ros2", str(exc).replace("\n", "; ")) from exc


def live_config(args: argparse.Namespace, cfg: Ros2IngestConfig) -> Any:
    from ..semantics import LiveConfig, SemanticsConfig

    over: dict[str, Any] = {"pose": {"source": getattr(args, "pose_source", None) or (
        "tracker" if cfg.pose_type == "tracker" else "external")}}  # fmt: skip
    if getattr(args, "voxel_size", None):
        over["fusion"] = {"voxel_size": args.voxel_size}
    sync = bool(getattr(args, "semantic_sync", False))
    return LiveConfig(
        preset=getattr(args, "preset", None),
        pace=None,
        max_frames=getattr(args, "max_frames", None),
        gaussians=not getattr(args, "no_gaussians", False),
        segmenter=getattr(args, "segmenter", "auto"),
        mapper_overrides=over,
        semantics=SemanticsConfig(
            background_integration=not sync,
            synchronous=sync,
            rate_hz=getattr(args, "semantic_rate", 2.0) or 2.0,
        ),
    )


def write_outputs(out: Path, mapper: Any, source: Ros2Source) -> int:
    from .._geometry import tq_from_pose

    out.mkdir(parents=True, exist_ok=True)
    triangles: int = mapper.save_mesh(out / "mesh.ply") if mapper.timings.frames else 0  # empty: no mesh
    with open(out / "trajectory.txt", "w") as fh:
        for _, t, T in mapper.trajectory:
            tt, q = tq_from_pose(T)
            fh.write(f"{t:.9f} " + " ".join(f"{v:.9f}" for v in [*tt, *q]) + "\n")
    with open(out / "frames.csv", "w") as fh:
        fh.write("index,timestamp,stamp_ns,handed_s\n")
        t0 = source.delivered[0][3] if source.delivered else 0.0
        for index, t, ns, mono in source.delivered:
            fh.write(f"{index},{t:.9f},{ns},{mono - t0:.4f}\n")
    return triangles


def run(args: argparse.Namespace) -> int:
    from ..semantics import run_live_mapping

    out: Path | None = args.out
    stop = threading.Event()
    source: Ros2Source | None = None
    beacon: IngestBeacon | None = None
    try:
        cfg = ingest_config(args)
        live = live_config(args, cfg)
        db = args.db or (f"sqlite:///{out / 'scene.db'}" if out is not None else "sqlite:///var/ros2_map.db")
        if db.startswith("sqlite:///"):
            Path(db.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: stop.set())
        source = Ros2Source(cfg)
        source.start()
        print(
            f"cogreal map ros2: {cfg.color_topic} + {cfg.depth_topic} ({cfg.info_topic}), pose {cfg.pose_type} "
            f"{cfg.pose_topic if cfg.pose_type != 'tracker' else ''} -> {db}",
            file=sys.stderr,
        )
        extra: dict[str, Any] = {}

        def done(mapper: Any) -> None:
            fps = mapper.fps()
            extra["fps_tracking_fusion"] = round(fps["tracking_fusion"], 2)
            extra["frames_fused"] = mapper.timings.frames
            extra["frames_skipped"] = mapper.timings.skipped
            extra["pose_counts"] = dict(mapper.poses.counts)
            if out is not None:
                extra["mesh_triangles"] = write_outputs(out, mapper, source)  # type: ignore[arg-type]

        if getattr(args, "ingest_beacon", None) is not None:
            beacon = IngestBeacon.create(args.ingest_beacon)
        t0 = time.perf_counter()
        result = run_live_mapping(source, db, stop, live, on_done=done, beacon=beacon)
        wall = time.perf_counter() - t0
        st = source.stats()
        metrics = {
            "source": "ros2",
            "frames": result.frames,
            "versions": result.versions,
            "objects": result.objects,
            "fps": round(result.fps, 2),
            "wall_s": round(wall, 2),
            **extra,
            "ingest": st.model_dump(mode="json"),
        }
        if source.error is not None:
            print(f"cogreal map ros2: {source.error}", file=sys.stderr)
        if out is not None:
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    except MapperError as exc:
        print(f"cogreal map ros2: {exc}", file=sys.stderr)
        return 2
    finally:
        if source is not None:
            source.close()
        if beacon is not None:
            beacon.close()
    print(json.dumps({k: metrics[k] for k in ("frames", "versions", "objects", "fps")}))
    return 0 if source is None or source.error is None else 1
