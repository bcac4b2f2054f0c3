"""Decoding of ROS ``sensor_msgs`` images, shared by the bag reader (``_rosbag``) and the live ROS 2
ingest (``mapper.ros2``). The functions take any object with the message's fields (a ``rosbags`` message
or an ``rclpy`` one)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from .._errors import DatasetError
from ._frame import F32


def _stamp(msg: Any) -> float:
    s = msg.header.stamp
    return float(s.sec) + 1e-9 * float(getattr(s, "nanosec", getattr(s, "nsec", 0)))


def raw_bytes(data: Any) -> np.ndarray:
    """A message's ``uint8[]`` field (bytes, ``array.array``, a numpy array) as a flat uint8 view."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).view(np.uint8).reshape(-1)
    return np.frombuffer(data, dtype=np.uint8)


def decode_image(msg: Any, field: str) -> np.ndarray:
    """An ``Image`` message as [H, W, C] uint8 RGB or [H, W] uint16/float32."""
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = raw_bytes(msg.data)
    table: dict[str, tuple[Any, int]] = {
        "rgb8": (np.uint8, 3),
        "bgr8": (np.uint8, 3),
        "rgba8": (np.uint8, 4),
        "bgra8": (np.uint8, 4),
        "mono8": (np.uint8, 1),
        "8uc1": (np.uint8, 1),
        "16uc1": (np.uint16, 1),
        "mono16": (np.uint16, 1),
        "32fc1": (np.float32, 1),
    }
    if enc not in table:
        raise DatasetError(field, f"unsupported image encoding {msg.encoding!r}")
    dt, ch = table[enc]
    item = np.dtype(dt).itemsize
    if step < w * ch * item or raw.size < h * step:
        raise DatasetError(field, f"data of {raw.size} bytes is too short for {w}x{h} {enc} step {step}")
    rows = raw[: h * step].reshape(h, step)[:, : w * ch * item]
    arr = np.ascontiguousarray(rows).view(dt)
    if bool(msg.is_bigendian) and item > 1:
        arr = arr.byteswap()
    arr = arr.reshape(h, w, ch) if ch > 1 else arr.reshape(h, w)
    if enc.startswith("bgr"):
        arr = arr[:, :, 2::-1]
    elif enc.startswith("rgba"):
        arr = arr[:, :, :3]
    elif ch == 1 and dt == np.uint8:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    return np.ascontiguousarray(arr)


def decode_compressed(msg: Any, field: str) -> np.ndarray:
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    fmt = str(msg.format).lower()
    if "compresseddepth" in fmt:
        data = data[12:]  # compressed_depth_image_transport header
        img = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH)
    else:
        img = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if img is not None:
            img = np.ascontiguousarray(img[:, :, ::-1])
    if img is None:
        raise DatasetError(field, f"cannot decode compressed image of format {msg.format!r}")
    return np.asarray(img)


def _to_depth(img: np.ndarray, field: str) -> F32:
    if img.ndim != 2:
        raise DatasetError(field, f"depth image must be single-channel, got {img.shape}")
    if img.dtype == np.uint16:
        return (img.astype(np.float32) / 1000.0).astype(np.float32)
    d = img.astype(np.float32)
    return np.where(np.isfinite(d), d, 0).astype(np.float32)
