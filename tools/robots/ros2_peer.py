"""A ROS 2 robot peer that behaves like a Nav2 robot, for tests and demos (a separate process, real DDS).

``python -m tools.robots.ros2_peer --scene SCENE.json [--domain-id N] [--time-scale K] [--start X Y YAW]``

It accepts goals on ``goal_pose`` (``geometry_msgs/PoseStamped``), plans each on the free floor of
the scene layout (the host's occupancy-grid planner, ``tools._planning``, on the same inflated
footprints), drives at 0.40 m/s / 0.45 rad/s (times ``--time-scale``), publishes its pose on
``amcl_pose`` (20 Hz), the goal status on ``navigate_to_pose/_action/status`` (on change and at
2 Hz), the planned path on ``plan`` (``nav_msgs/Path``), serves ``navigate_to_pose/_action/cancel_goal``
and can be told to fail over ``peer/fault`` (``std_msgs/String``): ``abort`` (the running or next
goal aborts), ``stall`` (it stops moving), ``die`` (the process exits at once), ``none``.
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

from scene_model import SceneModel

from .._config import PlannerConfig, ToolConfig
from .._errors import NoPathError
from .._planning import build_grid, plan_path
from .._types import Pose2D
from .._view import SceneView
from ._drive import DriveModel
from .ros2 import quaternion_from_yaw, yaw_from_quaternion

STATUS = {"accepted": 1, "executing": 2, "canceling": 3, "succeeded": 4, "canceled": 5, "aborted": 6}


class Nav2Peer:
    def __init__(self, scene_path: Path, start: tuple[float, float, float], time_scale: float) -> None:
        scene = SceneModel.model_validate_json(scene_path.read_text())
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
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import (
            DurabilityPolicy,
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
        pose_qos = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.pose_pub = node.create_publisher(PoseWithCovarianceStamped, "amcl_pose", pose_qos)
        self.status_pub = node.create_publisher(
            GoalStatusArray, "navigate_to_pose/_action/status", qos_profile_action_status_default
        )
        self.plan_pub = node.create_publisher(PathMsg, "plan", 10)
        node.create_subscription(PoseStamped, "goal_pose", self.on_goal, 10)
        node.create_subscription(String, "peer/fault", self.on_fault, 10)
        node.create_service(CancelGoal, "navigate_to_pose/_action/cancel_goal", self.on_cancel)
        self.PoseMsg = PoseWithCovarianceStamped
        self.last = time.monotonic()
        self.last_status = 0.0
        node.create_timer(0.02, self.step)
        node.create_timer(0.05, self.publish_pose)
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

    def on_goal(self, msg: Any) -> None:
        with self.lock:
            if self.active is not None:
                self._finish(self.active, "canceled")
            gid = uuid.uuid4().bytes
            stamp = self.node.get_clock().now().to_msg()
            self.goals[gid] = {"status": "accepted", "stamp": stamp}
            self.active = gid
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
            self._publish_status()  # acknowledge at once, not on the next control tick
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

    def publish_pose(self) -> None:
        with self.lock:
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
    a = ap.parse_args(argv)
    if not (0.0 < a.time_scale <= 100.0 and math.isfinite(a.time_scale)):
        print("--time-scale must be in (0, 100]", file=sys.stderr)
        return 2
    start = tuple(a.start) if a.start else None
    if start is None:
        sc = SceneModel.model_validate_json(a.scene.read_text())
        r = sc.robot
        start = (r.position[0], r.position[1], r.yaw) if r else (0.0, 0.0, 0.0)
    Nav2Peer(a.scene, start, a.time_scale).run(a.domain_id)  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
