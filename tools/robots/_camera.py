"""The robot peers' RGB-D camera: what a camera on the robot would see at its current pose, rendered
from the scene layout with the project's synthetic renderer (``mapper.datasets.SyntheticRenderer``:
Open3D raycasting, view-independent shading, exact depth and instance masks).

The camera sits ``height_m`` above the robot's floor point, looks along the robot's heading pitched
down by ``pitch_deg`` (an OpenCV camera: z forward, y down). Only the peers and the benchmark import
this module (it loads Open3D); the host side never does.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mapper._geometry import look_at
from mapper.datasets import Intrinsics, SyntheticRenderer
from scene_model import SceneLayout

from .._config import CameraSpec

F64 = npt.NDArray[np.float64]


class CameraConfig(CameraSpec):
    """The camera the peers render (``tools._config.CameraSpec``: what the tools' viewpoint planner assumes)."""

    def intrinsics(self) -> Intrinsics:
        f = self.focal_px
        return Intrinsics(
            width=self.width,
            height=self.height,
            fx=f,
            fy=f,
            cx=(self.width - 1) / 2,
            cy=(self.height - 1) / 2,
        )


def camera_pose(x: float, y: float, yaw: float, cfg: CameraConfig, floor_z: float = 0.0) -> F64:
    """``T_world_cam`` of the robot's camera with the robot at ``(x, y, yaw)``."""
    eye = np.array([x, y, floor_z + cfg.height_m])
    p = math.radians(cfg.pitch_deg)
    target = eye + np.array([math.cos(yaw) * math.cos(p), math.sin(yaw) * math.cos(p), -math.sin(p)])
    T: F64 = look_at(eye, target)
    return T


class RobotCamera:
    """Renders the robot camera's colour (uint8 RGB), depth (float32 m, 0 = nothing) and instance
    mask (layout id + 1, 0 = the room) at a robot pose."""

    def __init__(self, layout: SceneLayout, config: CameraConfig | None = None) -> None:
        self.layout = layout
        self.config = config or CameraConfig()
        self.K = self.config.intrinsics()
        self._renderer = SyntheticRenderer(layout)

    def pose(self, x: float, y: float, yaw: float) -> F64:
        return camera_pose(x, y, yaw, self.config, self.layout.floor_z)

    def render_at(
        self, T_world_cam: F64, K: Intrinsics | None = None
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.int32]]:
        """The view at a camera pose (at ``K``, by default the camera's own intrinsics)."""
        return self._renderer.render(self.K if K is None else K, T_world_cam)

    def render(
        self, x: float, y: float, yaw: float
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.int32], F64]:
        T = self.pose(x, y, yaw)
        color, depth, inst = self.render_at(T)
        return color, depth, inst, T
