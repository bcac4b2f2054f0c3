"""Live ROS 2 messages -> the mapper's types, strictly: anything that cannot be fused as is raises a
``MessageError`` whose ``kind`` is the counter it goes to. The image decoding itself is shared with the bag
reader (``mapper.datasets._ros_decode``). Messages are duck-typed (an ``rclpy`` message or any object
with its fields), so this module imports no ROS."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._errors import DatasetError, MessageError
from .._geometry import pose_from_tq
from ..datasets._frame import F32, F64, U8, Intrinsics, PoseSample
from ..datasets._ros_decode import decode_image, raw_bytes
from ._config import Ros2IngestConfig

MAX_SIDE = 8192  # pixels; larger images are refused before any allocation


def stamp_of(msg: Any) -> float:
    """``header.stamp`` in seconds; a negative or out-of-range stamp is a ``MessageError`` (``stamp``)."""
    s = msg.header.stamp
    sec, ns = int(s.sec), int(s.nanosec)
    if sec < 0 or not 0 <= ns < 1_000_000_000:
        raise MessageError("stamp", "header.stamp", f"invalid stamp {sec}.{ns:09d}")
    if sec == 0 and ns == 0:
        raise MessageError("stamp", "header.stamp", "zero stamp (the publisher did not set it)")
    return float(sec) + 1e-9 * float(ns)


def stamp_ns(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _check_frame(msg: Any, expected: str | None, field: str) -> None:
    if expected is None:
        return
    got = str(msg.header.frame_id).lstrip("/")
    if got != expected.lstrip("/"):
        raise MessageError("frame", field, f"frame_id {got!r}, expected {expected!r}")


def intrinsics_of(msg: Any) -> Intrinsics:
    """``sensor_msgs/CameraInfo`` -> ``Intrinsics`` (``k`` row-major: fx 0 cx / 0 fy cy / 0 0 1)."""
    w, h = int(msg.width), int(msg.height)
    if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
        raise MessageError("info", "camera_info.width/height", f"{w}x{h} is not a usable image size")
    k = [float(x) for x in msg.k]
    if len(k) != 9 or not all(math.isfinite(x) for x in k):
        raise MessageError("info", "camera_info.k", "must be 9 finite numbers")
    fx, cx, fy, cy = k[0], k[2], k[4], k[5]
    if not (fx > 0 and fy > 0):
        raise MessageError("info", "camera_info.k", f"focal lengths must be > 0, got fx={fx} fy={fy}")
    if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
        raise MessageError("info", "camera_info.k", f"principal point ({cx}, {cy}) is far outside the image")
    return Intrinsics(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy)


def distortion_of(msg: Any) -> bool:
    """True when the CameraInfo reports a non-zero distortion (the mapper assumes rectified images)."""
    d = [float(x) for x in msg.d]
    return any(abs(x) > 1e-9 for x in d if math.isfinite(x))


def _check_image(
    msg: Any, field: str, allowed: tuple[str, ...], K: Intrinsics, camera_frame: str | None
) -> str:
    enc = str(msg.encoding).lower()
    if enc not in allowed:
        raise MessageError(
            "encoding", f"{field}.encoding", f"{msg.encoding!r} is not one of {', '.join(allowed)}"
        )
    w, h = int(msg.width), int(msg.height)
    if (w, h) != (K.width, K.height):
        raise MessageError(
            "size", f"{field}.width/height", f"{w}x{h} differs from CameraInfo {K.width}x{K.height}"
        )
    item = {"rgb8": 3, "bgr8": 3, "16uc1": 2, "32fc1": 4}[enc]
    step, n = int(msg.step), raw_bytes(msg.data).size
    if step < w * item or step > 4 * w * item:
        raise MessageError("size", f"{field}.step", f"step {step} does not fit {w} px of {enc}")
    if n != h * step:
        raise MessageError("size", f"{field}.data", f"{n} bytes, expected height x step = {h * step}")
    _check_frame(msg, camera_frame, f"{field}.header.frame_id")
    return enc


def decode_color(msg: Any, K: Intrinsics, cfg: Ros2IngestConfig) -> U8:
    """``sensor_msgs/Image`` rgb8 / bgr8 -> ``[H, W, 3] uint8`` RGB."""
    _check_image(msg, "color", cfg.color_encodings, K, cfg.camera_frame)
    try:
        out: U8 = decode_image(msg, "color")
    except DatasetError as exc:
        raise MessageError("size", exc.field, exc.reason) from exc
    return out


def decode_depth(msg: Any, K: Intrinsics, cfg: Ros2IngestConfig) -> F32:
    """``sensor_msgs/Image`` 16UC1 (millimetres) / 32FC1 (metres) -> ``[H, W] float32`` metres, 0 = no
    return (NaN, inf, <= 0 and beyond ``depth_max_m`` included)."""
    enc = _check_image(msg, "depth", cfg.depth_encodings, K, cfg.camera_frame)
    try:
        img = decode_image(msg, "depth")
    except DatasetError as exc:
        raise MessageError("size", exc.field, exc.reason) from exc
    d = img.astype(np.float32) / np.float32(1000.0) if enc == "16uc1" else img.astype(np.float32)
    ok = np.isfinite(d) & (d > 0) & (d <= cfg.depth_max_m)
    out: F32 = np.where(ok, d, np.float32(0.0)).astype(np.float32)
    return out


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _pose_matrix(p: Any, field: str) -> F64:
    t = np.array([float(p.position.x), float(p.position.y), float(p.position.z)])
    q = np.array(
        [float(p.orientation.x), float(p.orientation.y), float(p.orientation.z), float(p.orientation.w)]
    )
    if not (_finite(*t) and _finite(*q)):
        raise MessageError("non_finite", field, "position / orientation must be finite")
    if np.abs(t).max() > 1e5:
        raise MessageError("non_finite", f"{field}.position", f"{t.tolist()} is beyond 100 km")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-2:
        raise MessageError("non_finite", f"{field}.orientation", f"quaternion norm {n:.4f} is not 1")
    return pose_from_tq(t, q / n)


def _sigma(cov: Any) -> float | None:
    c = [float(x) for x in cov]
    if len(c) != 36:
        return None
    diag = [c[0], c[7], c[14]]
    if not _finite(*diag) or min(diag) < 0 or max(diag) == 0:
        return None
    return math.sqrt(max(diag))


def pose_of(msg: Any, cfg: Ros2IngestConfig) -> PoseSample:
    """The camera's ``T_map_cam`` from one pose message: ``T_map_base @ T_base_cam`` (odometry: ``T_map_odom
    @ T_odom_base @ T_base_cam``), stamped with the message's stamp."""
    t = stamp_of(msg)
    sigma: float | None = None
    if cfg.pose_type == "amcl":
        _check_frame(msg, cfg.map_frame, "pose.header.frame_id")
        T = _pose_matrix(msg.pose.pose, "pose.pose.pose")
        sigma = _sigma(msg.pose.covariance)
    elif cfg.pose_type == "pose":
        _check_frame(msg, cfg.map_frame, "pose.header.frame_id")
        T = _pose_matrix(msg.pose, "pose.pose")
    elif cfg.pose_type == "odom":
        _check_frame(msg, cfg.odom_frame, "odom.header.frame_id")
        T = np.asarray(cfg.T_map_odom, dtype=np.float64) @ _pose_matrix(msg.pose.pose, "odom.pose.pose")
        sigma = _sigma(msg.pose.covariance)
    else:
        raise MessageError("pose_type", "pose_type", "the tracker takes no pose messages")
    T = T @ np.asarray(cfg.T_base_cam, dtype=np.float64)
    return PoseSample(timestamp=t, T=T, sigma=sigma)
