"""A ROS 2 robot peer that behaves like a Nav2 robot, for tests and demos (a separate process, real DDS).

``python -m tools.robots.ros2_peer --scene SCENE.json [--layout LAYOUT.json] [--domain-id N] [--time-scale K]
[--start X Y YAW] [--camera-hz HZ]``

It accepts goals on ``goal_pose`` (``geometry_msgs/PoseStamped``), plans each on the free floor of
the scene layout (the host's occupancy-grid planner, ``tools._planning``, on the same inflated
footprints), drives at 0.40 m/s / 0.45 rad/s (times ``--time-scale``), publishes its pose on
``amcl_pose`` (20 Hz), the goal status on ``navigate_to_pose/_action/status`` (on change and at
2 Hz), the planned path on ``plan`` (``nav_msgs/Path``), serves ``navigate_to_pose/_action/cancel_goal``
and can be told to fail over ``peer/fault`` (``std_msgs/String``): ``abort`` (the running or next
goal aborts), ``stall`` (it stops moving), ``die`` (the process exits at once), ``none``; the fault it
holds is echoed on ``peer/fault_state`` (reliable, transient local), so a sender knows it took effect.

With ``--layout`` (the scene's ground-truth ``SceneLayout``) it also publishes the RGB-D its camera
would see at its current pose (``tools.robots._camera``: the synthetic renderer, 160 x 120), at
``--camera-hz`` (real time) and once at every goal it reaches: ``camera/color/image_raw``
(``sensor_msgs/Image`` rgb8), ``camera/depth/image_raw`` (32FC1, metres), ``camera/color/camera_info``
(``sensor_msgs/CameraInfo``) and ``camera/pose`` (``geometry_msgs/PoseStamped``: the camera's pose in
``map``, OpenCV axes), all four with the same stamp, frame ``camera``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from scene_model import SceneLayout, SceneModel

from .._config import PlannerConfig, ToolConfig
from .._errors import NoPathError
from .._planning import build_grid, plan_path
from .._types import Pose2D
from .._view import SceneView
from ._camera import RobotCamera
from ._drive import DriveModel
from .ros2 import quaternion_from_matrix, quaternion_from_yaw, yaw_from_quaternion

STATUS = {"accepted": 1, "executing": 2, "canceling": 3, "succeeded": 4, "canceled": 5, "aborted": 6}


class Nav2Peer:
    def __init__(
        self,
        scene_path: Path,
        start: tuple[float, float, float],
        time_scale: float,
        layout: SceneLayout | None = None,
        camera_hz: float = 2.0,
    ) -> None:
        scene = SceneModel.model_validate_json(scene_path.read_text())
        self.camera = RobotCamera(layout) if layout is not None else None
        self.camera_hz = camera_hz
        self.frames_sent = 0
        self.snap = False  # publish a frame at the next camera tick (a goal was reached)
        self.grid = build_grid(SceneView(scene), ToolConfig())
        self.planner = PlannerConfig()
        self.drive = DriveModel(*start)
        self.time_scale = time_scale
        self.lock = threading.Lock()
        self.goals: dict[bytes, dict[str, Any]] = {}  # uuid -> {status, stamp}
        self.active: bytes | None = None
        self.fault = "none"
        self.abort_at: float | None = None
        self.dirty = True

    def run(self, domain_id: int | None) -> None:
        import rclpy
        from action_msgs.msg import GoalStatus, GoalStatusArray
        from action_msgs.srv import CancelGoal
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from nav_msgs.msg import Path as PathMsg
        from rclpy.duration import Duration
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import (
            DurabilityPolicy,
            LivelinessPolicy,
            QoSProfile,
            ReliabilityPolicy,
            qos_profile_action_status_default,
        )
        from std_msgs.msg import String

        rclpy.init(domain_id=domain_id)
        node = rclpy.create_node("nav2_peer")
        self.node = node
        self.GoalStatus, self.GoalStatusArray, self.PoseStamped, self.PathMsg = (
            GoalStatus,
            GoalStatusArray,
            PoseStamped,
            PathMsg,
        )
        pose_qos = QoSProfile(  # offers automatic liveliness with a 0.4 s lease (the host may ask for it)
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            liveliness=LivelinessPolicy.AUTOMATIC,
            liveliness_lease_duration=Duration(nanoseconds=400_000_000),
        )
        self.pose_pub = node.create_publisher(PoseWithCovarianceStamped, "amcl_pose", pose_qos)
        self.status_pub = node.create_publisher(
            GoalStatusArray, "navigate_to_pose/_action/status", qos_profile_action_status_default
        )
        self.plan_pub = node.create_publisher(PathMsg, "plan", 10)
        node.create_subscription(PoseStamped, "goal_pose", self.on_goal, 10)
        node.create_subscription(String, "peer/fault", self.on_fault, 10)
        self.String = String
        self.fault_pub = node.create_publisher(
            String,
            "peer/fault_state",
            QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
            ),
        )
        node.create_service(CancelGoal, "navigate_to_pose/_action/cancel_goal", self.on_cancel)
        self.PoseMsg = PoseWithCovarianceStamped
        self.last = time.monotonic()
        self.last_status = 0.0
        node.create_timer(0.02, self.step)
        node.create_timer(0.05, self.publish_pose)
        if self.camera is not None:
            from geometry_msgs.msg import PoseStamped as CamPose
            from sensor_msgs.msg import CameraInfo, Image

            self.Image, self.CameraInfo, self.CamPose = Image, CameraInfo, CamPose
            self.color_pub = node.create_publisher(Image, "camera/color/image_raw", 5)
            self.depth_pub = node.create_publisher(Image, "camera/depth/image_raw", 5)
            self.info_pub = node.create_publisher(CameraInfo, "camera/color/camera_info", 5)
            self.cam_pose_pub = node.create_publisher(CamPose, "camera/pose", 5)
            self.last_frame = 0.0
            # rendering runs beside the executor, so goals and cancels are never queued behind a frame
            threading.Thread(target=self.camera_loop, name="camera", daemon=True).start()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        print("nav2_peer ready", flush=True)
        try:
            ex.spin()
        except KeyboardInterrupt:
            pass

    # -- callbacks ------------------------------------------------------------------------------
    def on_fault(self, msg: Any) -> None:
        f = str(msg.data)
        if f == "die":
            os._exit(3)
        with self.lock:
            self.fault = f
            if f == "abort" and self.active is not None:
                self.abort_at = time.monotonic()
        self.fault_pub.publish(self.String(data=f))  # after it took effect

    def on_goal(self, msg: Any) -> None:
        with self.lock:
            if self.active is not None:
                self._finish(self.active, "canceled")
            gid = uuid.uuid4().bytes
            stamp = self.node.get_clock().now().to_msg()
            self.goals[gid] = {"status": "accepted", "stamp": stamp}
            self.active = gid
            self._publish_status()  # accepted at once (as Nav2's action server does), then planned
            q = msg.pose.orientation
            yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
            gx, gy = float(msg.pose.position.x), float(msg.pose.position.y)
            d = self.drive
            try:
                path = plan_path(self.grid, Pose2D(x=d.x, y=d.y, yaw=d.yaw), (gx, gy), self.planner)
            except NoPathError:
                self._finish(gid, "aborted")
                return
            self.drive.follow(list(path.points[1:]), yaw)
            self.goals[gid]["status"] = "executing"
            if self.fault == "abort":
                self.abort_at = time.monotonic() + 1.0 / self.time_scale
            self._publish_status()
            out = self.PathMsg()
            out.header.frame_id = "map"
            out.header.stamp = stamp
            for x, y in path.points:
                ps = self.PoseStamped()
                ps.header.frame_id = "map"
                ps.pose.position.x, ps.pose.position.y = float(x), float(y)
                out.poses.append(ps)
            self.plan_pub.publish(out)

    def on_cancel(self, req: Any, resp: Any) -> Any:
        want = bytes(int(b) for b in req.goal_info.goal_id.uuid)
        with self.lock:
            g = self.goals.get(want)
            if g is None:
                resp.return_code = 2  # ERROR_UNKNOWN_GOAL_ID
            elif g["status"] in ("succeeded", "canceled", "aborted"):
                resp.return_code = 3  # ERROR_GOAL_TERMINATED
            else:
                resp.return_code = 0
                info = self.GoalStatus().goal_info
                info.goal_id.uuid = list(want)
                resp.goals_canceling.append(info)
                g["status"] = "canceling"
                self._publish_status()
                self.drive.stop()
                self._finish(want, "canceled")
        return resp

    def _finish(self, gid: bytes, status: str) -> None:
        self.goals[gid]["status"] = status
        if self.active == gid:
            self.active = None
            self.drive.stop()
            self.abort_at = None
        self.dirty = True

    def step(self) -> None:
        now = time.monotonic()
        dt = (now - self.last) * self.time_scale
        self.last = now
        with self.lock:
            if self.active is not None:
                if self.abort_at is not None and now >= self.abort_at:
                    self._finish(self.active, "aborted")
                elif self.fault != "stall" and self.drive.step(dt):
                    self._finish(self.active, "succeeded")
                    self._send_pose()  # the final pose goes out before the status that says so
                    self.snap = True
            if self.dirty or now - self.last_status > 0.5:
                self._publish_status()

    def _publish_status(self) -> None:
        arr = self.GoalStatusArray()
        for gid, g in list(self.goals.items())[-20:]:
            st = self.GoalStatus()
            st.goal_info.goal_id.uuid = list(gid)
            st.goal_info.stamp = g["stamp"]
            st.status = STATUS[g["status"]]
            arr.status_list.append(st)
        self.status_pub.publish(arr)
        self.dirty = False
        self.last_status = time.monotonic()

    def camera_loop(self) -> None:
        while True:
            time.sleep(0.02)
            now = time.monotonic()
            if not self.snap and now - self.last_frame < 1.0 / self.camera_hz:
                continue
            self.snap = False
            self.last_frame = now
            self.publish_frame()

    def publish_frame(self) -> None:
        """Render the camera's view at the current pose and publish colour, depth, info and pose."""
        assert self.camera is not None
        with self.lock:
            x, y, yaw = self.drive.x, self.drive.y, self.drive.yaw
        color, depth, _inst, T = self.camera.render(x, y, yaw)
        stamp = self.node.get_clock().now().to_msg()
        K = self.camera.K
        for pub, arr, enc, bpp in (
            (self.color_pub, color, "rgb8", 3),
            (self.depth_pub, depth, "32FC1", 4),
        ):
            im = self.Image()
            im.header.stamp, im.header.frame_id = stamp, "camera"
            im.height, im.width, im.encoding = K.height, K.width, enc
            im.is_bigendian, im.step = 0, K.width * bpp
            im.data = arr.tobytes()
            pub.publish(im)
        info = self.CameraInfo()
        info.header.stamp, info.header.frame_id = stamp, "camera"
        info.height, info.width = K.height, K.width
        info.k = [K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0]
        self.info_pub.publish(info)
        cp = self.CamPose()
        cp.header.stamp, cp.header.frame_id = stamp, "map"
        cp.pose.position.x, cp.pose.position.y, cp.pose.position.z = (float(v) for v in T[:3, 3])
        qx, qy, qz, qw = quaternion_from_matrix(T)
        cp.pose.orientation.x, cp.pose.orientation.y = qx, qy
        cp.pose.orientation.z, cp.pose.orientation.w = qz, qw
        self.cam_pose_pub.publish(cp)
        self.frames_sent += 1

    def publish_pose(self) -> None:
        with self.lock:
            self._send_pose()

    def _send_pose(self) -> None:
        """Publish the drive's pose (the caller holds ``self.lock``)."""
        x, y, yaw = self.drive.x, self.drive.y, self.drive.yaw
        m = self.PoseMsg()
        m.header.frame_id = "map"
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.pose.pose.position.x, m.pose.pose.position.y = x, y
        qx, qy, qz, qw = quaternion_from_yaw(yaw)
        o = m.pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self.pose_pub.publish(m)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ros2_peer", description=__doc__.split("\n")[0])
    ap.add_argument("--scene", type=Path, required=True, help="a Scene Model JSON file (the layout)")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--time-scale", type=float, default=1.0)
    ap.add_argument("--start", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"))
    ap.add_argument("--layout", type=Path, default=None, help="the SceneLayout JSON its camera renders")
    ap.add_argument("--camera-hz", type=float, default=2.0, help="camera frames per second (real time)")
    a = ap.parse_args(argv)
    if not (0.0 < a.camera_hz <= 30.0 and math.isfinite(a.camera_hz)):
        print("--camera-hz must be in (0, 30]", file=sys.stderr)
        return 2
    if not (0.0 < a.time_scale <= 100.0 and math.isfinite(a.time_scale)):
        print("--time-scale must be in (0, 100]", file=sys.stderr)
        return 2
    start = tuple(a.start) if a.start else None
    if start is None:
        sc = SceneModel.model_validate_json(a.scene.read_text())
        r = sc.robot
        start = (r.position[0], r.position[1], r.yaw) if r else (0.0, 0.0, 0.0)
    layout = SceneLayout.model_validate_json(a.layout.read_text()) if a.layout else None
    Nav2Peer(a.scene, start, a.time_scale, layout, a.camera_hz).run(a.domain_id)  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
