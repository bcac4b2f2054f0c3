"""Play a recorded RGB-D dataset as a robot's ROS 2 camera + pose: ``python -m mapper.ros2.replay DATA``.

Publishes per frame, at ``--rate`` Hz, ``CameraInfo``, the camera's pose (``--pose-type``: PoseStamped,
PoseWithCovarianceStamped or Odometry, in ``map`` / ``odom``), then colour (rgb8 / bgr8) and depth
(16UC1 millimetres / 32FC1 metres), all stamped ``start + frame time``. Real data is first gravity-aligned
exactly as the offline mapper does it (``mapper.datasets.gravity_align``), so the published ``map`` frame is
z up with the floor at 0, as a robot's map is. ``--log FILE`` writes one JSON line per frame (dataset
index, stamp in ns); the last stdout line is a JSON summary. The test and demo publisher of the live
ingest (``mapper.ros2``); it shares no code with ``tools.robots``."""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from typing import Any

import numpy as np


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mapper.ros2.replay", description=__doc__)
    p.add_argument("data", help="dataset folder (Redwood / TUM / Replica), as for 'cogreal map'")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--rate", type=float, default=30.0, help="frames per second (0: as fast as possible)")
    p.add_argument("--frames", type=int, default=None, help="publish at most this many frames")
    p.add_argument("--color-topic", default="camera/color/image_raw")
    p.add_argument("--depth-topic", default="camera/aligned_depth_to_color/image_raw")
    p.add_argument("--info-topic", default="camera/color/camera_info")
    p.add_argument("--pose-topic", default="camera_pose")
    p.add_argument("--pose-type", choices=["pose", "amcl", "odom"], default="pose")
    p.add_argument("--color-encoding", choices=["rgb8", "bgr8"], default="rgb8")
    p.add_argument("--depth-encoding", choices=["16UC1", "32FC1"], default="16UC1")
    p.add_argument("--qos", choices=["sensor", "reliable"], default="reliable")
    p.add_argument("--qos-depth", type=int, default=10)
    p.add_argument("--camera-frame", default="camera_color_optical_frame")
    p.add_argument("--gravity-align", choices=["auto", "off"], default="auto")
    p.add_argument("--wait-subscribers", type=float, default=30.0, help="wait for the mapper this long, s")
    p.add_argument(
        "--settle", type=float, default=1.0, help="after matching, wait this long (the readers match too), s"
    )
    p.add_argument(
        "--linger", type=float, default=1.0, help="keep the node up this long after the last frame"
    )
    p.add_argument("--prefetch", type=int, default=30, help="frames decoded ahead of publishing")
    p.add_argument("--log", default=None, help="JSON lines: {index, stamp_ns} per published frame")
    return p.parse_args(argv)


def _qos(reliable: bool, depth: int) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def _stamp(msg: Any, ns: int, frame_id: str) -> None:
    msg.header.stamp.sec = ns // 1_000_000_000
    msg.header.stamp.nanosec = ns % 1_000_000_000
    msg.header.frame_id = frame_id


def image_msg(arr: np.ndarray, encoding: str, ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import Image

    m = Image()
    _stamp(m, ns, frame_id)
    m.height, m.width = int(arr.shape[0]), int(arr.shape[1])
    m.encoding = encoding
    m.is_bigendian = 0
    a = np.ascontiguousarray(arr)
    m.step = int(a.strides[0])
    m.data = a.tobytes()
    return m


def info_msg(K: Any, ns: int, frame_id: str) -> Any:
    from sensor_msgs.msg import CameraInfo

    m = CameraInfo()
    _stamp(m, ns, frame_id)
    m.width, m.height = K.width, K.height
    m.distortion_model = "plumb_bob"
    m.d = [0.0] * 5
    m.k = [K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0]
    m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    m.p = [K.fx, 0.0, K.cx, 0.0, 0.0, K.fy, K.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m


def pose_msg(kind: str, T: np.ndarray, ns: int) -> Any:
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry

    from mapper._geometry import tq_from_pose

    t, q = tq_from_pose(T)
    m: Any = {"pose": PoseStamped, "amcl": PoseWithCovarianceStamped, "odom": Odometry}[kind]()
    _stamp(m, ns, "odom" if kind == "odom" else "map")
    p = m.pose if kind == "pose" else m.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in t)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)
    if kind == "odom":
        m.child_frame_id = "camera"
    if kind != "pose":
        m.pose.covariance = [1e-4 if i % 7 == 0 else 0.0 for i in range(36)]
    return m


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    import rclpy
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import CameraInfo, Image

    from mapper.datasets import GravityAlignConfig, gravity_align, open_dataset

    ds: Any = open_dataset(args.data)
    if args.gravity_align != "off":
        ds = gravity_align(ds, GravityAlignConfig())
    n = len(ds) if args.frames is None else min(len(ds), args.frames)
    ref = ds.reference_trajectory()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("cogreal_replay", context=ctx)
    qos = _qos(args.qos == "reliable", args.qos_depth)
    pose_type = {"pose": PoseStamped, "amcl": PoseWithCovarianceStamped, "odom": Odometry}[args.pose_type]
    pubs = {
        "info": node.create_publisher(CameraInfo, args.info_topic, qos),
        "pose": node.create_publisher(pose_type, args.pose_topic, _qos(True, 50)),
        "color": node.create_publisher(Image, args.color_topic, qos),
        "depth": node.create_publisher(Image, args.depth_topic, qos),
    }
    end = time.monotonic() + args.wait_subscribers
    while time.monotonic() < end and not all(p.get_subscription_count() > 0 for p in pubs.values()):
        time.sleep(0.05)
    matched = {k: p.get_subscription_count() for k, p in pubs.items()}
    # discovery settles both ways (a reader drops samples of writers it has not matched yet); CameraInfo
    # goes out meanwhile, as a camera driver's does, so the mapper knows the camera before the first frame
    K0 = ds[0].intrinsics
    settle_end = time.monotonic() + args.settle
    while time.monotonic() < settle_end:
        pubs["info"].publish(info_msg(K0, time.time_ns(), args.camera_frame))
        time.sleep(0.1)
    log = open(args.log, "w") if args.log else None
    frames: queue.Queue[Any] = queue.Queue(maxsize=max(1, args.prefetch))

    def load() -> None:  # decoding JPEG/PNG off the publishing thread keeps the rate
        for k in range(n):
            frames.put(ds[k])

    threading.Thread(target=load, name="replay-load", daemon=True).start()
    start_ns = time.time_ns()
    t_wall0 = time.monotonic()
    sent = 0
    for i in range(n):
        f = frames.get()
        T = f.T_world_cam if f.T_world_cam is not None else (ref[i].T if ref else None)
        ns = start_ns + round(float(f.timestamp) * 1e9)
        if args.rate > 0:
            wait = t_wall0 + i / args.rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        color = f.color if args.color_encoding == "rgb8" else f.color[:, :, ::-1]
        if args.depth_encoding == "16UC1":
            depth = np.clip(np.round(f.depth * 1000.0), 0, 65535).astype(np.uint16)
        else:
            depth = f.depth.astype(np.float32)
        pubs["info"].publish(info_msg(f.intrinsics, ns, args.camera_frame))
        if T is not None:
            pubs["pose"].publish(pose_msg(args.pose_type, T, ns))
        pubs["color"].publish(image_msg(color, args.color_encoding, ns, args.camera_frame))
        pubs["depth"].publish(image_msg(depth, args.depth_encoding.upper(), ns, args.camera_frame))
        sent += 1
        if log is not None:
            log.write(json.dumps({"index": i, "stamp_ns": ns}) + "\n")
            log.flush()
    wall = time.monotonic() - t_wall0
    if log is not None:
        log.close()
    time.sleep(args.linger)
    node.destroy_node()
    ctx.try_shutdown()
    print(json.dumps({"frames": sent, "wall_s": round(wall, 3), "rate_hz": round(sent / wall, 2) if wall else None,
                      "subscribers": matched}))  # fmt: skip
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
