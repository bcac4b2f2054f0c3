"""Settings of the live ROS 2 RGB-D ingest: topics, QoS, frames, encodings, time matching."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]
PoseType = Literal["amcl", "odom", "pose", "tracker"]
TOPIC = r"^/?[A-Za-z_~][A-Za-z0-9_/~]*$"
FRAME = r"^[A-Za-z0-9_/.\-]{0,128}$"

COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16uc1", "32fc1")  # 16UC1: millimetres (REP 118's uint16), 32FC1: metres

Matrix4 = tuple[
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
]
IDENTITY: Matrix4 = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


class QoSConfig(BaseModel):
    """One subscription's QoS. The default is ROS 2's sensor-data profile (best effort, volatile, keep
    last 5): it matches reliable and best-effort publishers alike and never back-pressures a camera."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    reliability: Reliability = "best_effort"
    durability: Durability = "volatile"
    depth: int = Field(default=5, ge=1, le=1000)


class Ros2IngestConfig(BaseModel):
    """Where the robot's RGB-D and pose come from and how they are paired (see docs/robots.md)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    domain_id: int | None = Field(default=None, ge=0, le=232, description="ROS_DOMAIN_ID (None: the env's)")
    namespace: str = Field(default="", max_length=100, pattern=r"^(/?[A-Za-z][A-Za-z0-9_]*)*$")
    node_name: str = Field(default="cogreal_mapper", pattern=r"^[A-Za-z][A-Za-z0-9_]*$")
    color_topic: str = Field(default="camera/color/image_raw", pattern=TOPIC, max_length=200)
    depth_topic: str = Field(default="camera/aligned_depth_to_color/image_raw", pattern=TOPIC, max_length=200)
    info_topic: str = Field(default="camera/color/camera_info", pattern=TOPIC, max_length=200)
    pose_topic: str = Field(default="amcl_pose", pattern=TOPIC, max_length=200)
    pose_type: PoseType = Field(
        default="amcl",
        description="amcl: geometry_msgs/PoseWithCovarianceStamped; odom: nav_msgs/Odometry; pose: "
        "geometry_msgs/PoseStamped; tracker: no pose topic, the mapper's own tracker",
    )
    image_qos: QoSConfig = QoSConfig()
    info_qos: QoSConfig = QoSConfig()
    pose_qos: QoSConfig = Field(
        default=QoSConfig(reliability="reliable", depth=100),
        description="reliable: Nav2's amcl_pose and odometry publishers are reliable, and a lost pose costs frames",
    )
    map_frame: str = Field(default="map", pattern=FRAME, description="the pose's header.frame_id")
    odom_frame: str = Field(default="odom", pattern=FRAME, description="odometry's header.frame_id")
    camera_frame: str | None = Field(
        default=None, pattern=FRAME, description="required header.frame_id of the images (None: any)"
    )
    T_map_odom: Matrix4 = Field(default=IDENTITY, description="odom in map (pose_type odom only), 4x4")
    T_base_cam: Matrix4 = Field(
        default=IDENTITY,
        description="the camera's optical frame in the pose's child frame (base_link for amcl/odom), 4x4; "
        "identity when the pose topic carries the camera's own pose",
    )
    color_encodings: tuple[str, ...] = Field(default=COLOR_ENCODINGS, min_length=1)
    depth_encodings: tuple[str, ...] = Field(default=DEPTH_ENCODINGS, min_length=1)
    depth_max_m: float = Field(default=20.0, gt=0, le=1000, description="depth beyond this is invalid (0)")
    slop_s: float = Field(default=0.02, gt=0, le=1.0, description="colour/depth stamps pair within this")
    queue_size: int = Field(
        default=30, ge=1, le=1000, description="unpaired messages kept per stream (30: 1 s of skew at 30 Hz)"
    )
    pose_wait_s: float = Field(
        default=3.0,
        ge=0,
        le=30.0,
        description="a paired frame waits this long for a pose after it (3 s: Fast DDS repairs a lost reliable "
        "sample on its next heartbeat, and a reliable reader delivers nothing after the gap until then)",
    )
    time_offset_s: float = Field(
        default=0.0, ge=-10.0, le=10.0, description="pose clock - image clock (the mapper's time offset)"
    )
    max_gap_s: float = Field(default=0.5, gt=0, le=10.0, description="poses further apart: no interpolation")
    frame_queue: int = Field(
        default=4, ge=1, le=10000, description="decoded frames waiting for the mapper; full: oldest dropped"
    )
    wait_info_s: float = Field(default=30.0, gt=0, le=3600, description="no CameraInfo by then: an error")
    idle_timeout_s: float | None = Field(
        default=None, gt=0, le=86400, description="end the stream after this long without a frame"
    )
    max_frames: int | None = Field(default=None, gt=0)

    @field_validator("T_map_odom", "T_base_cam")
    @classmethod
    def _rigid(cls, v: Matrix4) -> Matrix4:
        import numpy as np

        T = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
            raise ValueError("must be a finite 4x4 rigid transform with last row 0 0 0 1")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not math.isclose(
            float(np.linalg.det(R)), 1.0, abs_tol=1e-6
        ):
            raise ValueError("rotation block is not a rotation")
        return v

    @field_validator("color_encodings", "depth_encodings")
    @classmethod
    def _encodings(cls, v: tuple[str, ...], info: object) -> tuple[str, ...]:
        out = tuple(e.lower() for e in v)
        allowed = COLOR_ENCODINGS if getattr(info, "field_name", "") == "color_encodings" else DEPTH_ENCODINGS
        bad = [e for e in out if e not in allowed]
        if bad:
            raise ValueError(f"unsupported {bad}; supported: {', '.join(allowed)}")
        return out
