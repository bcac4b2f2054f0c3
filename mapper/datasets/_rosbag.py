"""ROS 1 / ROS 2 bags through ``rosbags`` (no ROS install): colour ``Image``/``CompressedImage``, depth
``Image`` (16UC1 millimetres or 32FC1 metres, or ``compressedDepth``), ``CameraInfo``, ``/tf`` + ``/tf_static``,
``Odometry`` and ``Imu``. Colour and depth are paired by nearest stamp; poses come from the tf chain
``world_frame -> camera_frame`` when it resolves, else from odometry composed with ``T_base_cam``."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from .._errors import DatasetError, DatasetNotFoundError
from .._geometry import interpolate_poses, pose_from_tq
from ._frame import F64, U8, Frame, Intrinsics, PoseSample, SequenceDataset
from ._ros_decode import _stamp, _to_depth, decode_compressed, decode_image
from ._tum import associate

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
ODOM = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"


class RosbagTopics(BaseModel):
    """Which topics and frames to read; ``None`` topics are auto-detected by type and name."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    color: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    odometry: str | None = None
    imu: str | None = None
    world_frame: str = "map"
    camera_frame: str | None = None
    T_base_cam: tuple[tuple[float, ...], ...] = Field(
        default=((1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)),
        description="camera pose in the odometry child frame (used with odometry poses)",
    )
    max_dt: float = Field(default=0.02, gt=0, description="colour/depth pairing tolerance, seconds")


class _TfGraph:
    def __init__(self) -> None:
        self.edges: dict[tuple[str, str], list[tuple[float, F64]]] = {}

    def add(self, parent: str, child: str, t: float, T: F64) -> None:
        self.edges.setdefault((parent.lstrip("/"), child.lstrip("/")), []).append((t, T))

    def lookup(self, target: str, source: str, t: float) -> F64 | None:
        """``T_target_source`` at time ``t`` or ``None`` when the chain does not resolve."""
        adj: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
        for p, c in self.edges:
            adj.setdefault(p, []).append((c, (p, c), False))
            adj.setdefault(c, []).append((p, (p, c), True))
        prev: dict[str, tuple[str, tuple[str, str], bool] | None] = {target: None}
        q = deque([target])
        while q:
            n = q.popleft()
            for m, e, inv in adj.get(n, []):
                if m not in prev:
                    prev[m] = (n, e, inv)
                    q.append(m)
        if source not in prev:
            return None
        T = np.eye(4)
        node = source
        while (step := prev[node]) is not None:
            parent, edge, inv = step
            Te = self._edge_at(edge, t)
            T = (np.linalg.inv(Te) if inv else Te) @ T
            node = parent
        return T

    def _edge_at(self, edge: tuple[str, str], t: float) -> F64:
        samples = sorted(self.edges[edge], key=lambda s: s[0])
        times = np.array([s[0] for s in samples])
        poses = np.stack([s[1] for s in samples])
        tc = float(np.clip(t, times[0], times[-1]))
        out: F64 = interpolate_poses(times, poses, np.array([tc]))[0]
        return out


def _tf_of(tr: Any) -> F64:
    p, r = tr.translation, tr.rotation
    return pose_from_tq(np.array([p.x, p.y, p.z]), np.array([r.x, r.y, r.z, r.w]))


class RosbagDataset(SequenceDataset):
    def __init__(
        self,
        path: str | Path,
        topics: RosbagTopics | None = None,
        intrinsics: Intrinsics | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise DatasetNotFoundError(str(self.path), "bag does not exist")
        self.name = self.path.stem
        topics = topics or RosbagTopics()
        self.topics = topics
        colors: list[tuple[float, Any, str]] = []
        depths: list[tuple[float, Any, str]] = []
        info: Any = None
        odom: list[tuple[float, F64]] = []
        imu: list[tuple[float, F64]] = []
        self._tf = _TfGraph()
        try:
            with AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
                conns = reader.connections
                ctopic = topics.color or self._guess(
                    conns, (IMAGE, COMPRESSED), ("color", "rgb", "image"), "depth"
                )
                dtopic = topics.depth or self._guess(conns, (IMAGE, COMPRESSED), ("depth",))
                if ctopic is None or dtopic is None:
                    raise DatasetError("topics", "no colour and depth image topics found in the bag")
                itopic = topics.camera_info or self._guess(conns, (INFO,), ("color", "rgb", ""), "depth")
                otopic = topics.odometry or self._guess(conns, (ODOM,), ("",))
                utopic = topics.imu or self._guess(conns, (IMU,), ("",))
                for conn, _, raw in reader.messages():
                    if conn.topic not in {ctopic, dtopic, itopic, otopic, utopic, "/tf", "/tf_static"}:
                        continue
                    msg: Any = reader.deserialize(raw, conn.msgtype)
                    if conn.topic == ctopic:
                        colors.append((_stamp(msg), msg, conn.msgtype))
                    elif conn.topic == dtopic:
                        depths.append((_stamp(msg), msg, conn.msgtype))
                    elif conn.topic == itopic and info is None:
                        info = msg
                    elif conn.topic == otopic:
                        pp = msg.pose.pose
                        T = pose_from_tq(
                            np.array([pp.position.x, pp.position.y, pp.position.z]),
                            np.array(
                                [pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w]
                            ),
                        )
                        odom.append((_stamp(msg), T))
                    elif conn.topic == utopic:
                        w = msg.angular_velocity
                        imu.append((_stamp(msg), np.array([w.x, w.y, w.z])))
                    elif conn.msgtype == TF:
                        for tr in msg.transforms:
                            self._tf.add(
                                tr.header.frame_id, tr.child_frame_id, _stamp(tr), _tf_of(tr.transform)
                            )
        except AnyReaderError as exc:
            raise DatasetError(str(self.path), f"rosbags cannot read this bag: {exc}") from exc
        pairs = associate([c[0] for c in colors], [d[0] for d in depths], topics.max_dt)
        if not pairs:
            raise DatasetError(str(self.path), f"no colour/depth pair within {topics.max_dt} s")
        self._pairs = [(colors[i], depths[j]) for i, j in pairs]
        if intrinsics is None:
            if info is None:
                raise DatasetError("camera_info", "no CameraInfo in the bag and no intrinsics given")
            k = list(getattr(info, "k", getattr(info, "K", [])))
            intrinsics = Intrinsics(
                width=int(info.width), height=int(info.height), fx=k[0], fy=k[4], cx=k[2], cy=k[5]
            )
        self.intrinsics = intrinsics
        self._odom = sorted(odom, key=lambda s: s[0])
        self._imu = sorted(imu, key=lambda s: s[0])
        self._T_base_cam = np.array(topics.T_base_cam, dtype=np.float64)

    @staticmethod
    def _guess(
        conns: Sequence[Any], types: tuple[str, ...], words: tuple[str, ...], exclude: str | None = None
    ) -> str | None:
        for word in words:
            for c in conns:
                name = str(c.topic).lower()
                if c.msgtype in types and word in name and (exclude is None or exclude not in name):
                    return str(c.topic)
        return None

    def __len__(self) -> int:
        return len(self._pairs)

    def pose_at(self, t: float) -> F64 | None:
        if self.topics.camera_frame:
            T = self._tf.lookup(self.topics.world_frame, self.topics.camera_frame, t)
            if T is not None:
                return T
        if self._odom and self._odom[0][0] - 0.05 <= t <= self._odom[-1][0] + 0.05:
            times = np.array([s[0] for s in self._odom])
            poses = np.stack([s[1] for s in self._odom])
            Tb = interpolate_poses(times, poses, np.array([np.clip(t, times[0], times[-1])]))[0]
            out: F64 = Tb @ self._T_base_cam
            return out
        return None

    def _load(self, index: int) -> Frame:
        (tc, cmsg, ctype), (_, dmsg, dtype) = self._pairs[index]
        color_img = decode_compressed(cmsg, "color") if ctype == COMPRESSED else decode_image(cmsg, "color")
        if color_img.ndim != 3 or color_img.dtype != np.uint8:
            raise DatasetError("color", f"colour topic decoded to {color_img.shape} {color_img.dtype}")
        color: U8 = color_img
        dimg = decode_compressed(dmsg, "depth") if dtype == COMPRESSED else decode_image(dmsg, "depth")
        depth = _to_depth(dimg, "depth")
        if depth.shape != color.shape[:2]:
            depth = np.asarray(
                cv2.resize(depth, (color.shape[1], color.shape[0]), interpolation=cv2.INTER_NEAREST),
                dtype=np.float32,
            )
        K = self.intrinsics
        if (K.width, K.height) != (color.shape[1], color.shape[0]):
            K = K.scaled(color.shape[1], color.shape[0])
        gyro = None
        if self._imu:
            times = np.array([s[0] for s in self._imu])
            j = int(np.argmin(np.abs(times - tc)))
            if abs(times[j] - tc) < 0.05:
                gyro = self._imu[j][1]
        return Frame(
            index=index,
            timestamp=tc,
            color=color,
            depth=depth,
            intrinsics=K,
            T_world_cam=self.pose_at(tc),
            gyro=gyro,
        )

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        out = []
        for (tc, _, _), _ in self._pairs:
            T = self.pose_at(tc)
            if T is not None:
                out.append(PoseSample(timestamp=tc, T=T))
        return out or None
