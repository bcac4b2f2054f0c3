"""ROS 2 adapter: drives a Nav2 robot through Nav2's topic interface, on rclpy (Fast DDS).

``nav2_msgs`` is not on PyPI, so the ``NavigateToPose`` action client cannot be built from the
registry wheels alone; this adapter uses the interface every Nav2 ``bt_navigator`` exposes without
custom types:

* goal: ``geometry_msgs/PoseStamped`` on ``goal_pose`` (what RViz's "Nav2 Goal" publishes; the
  navigator turns it into a ``NavigateToPose`` goal with its own UUID);
* progress: ``action_msgs/GoalStatusArray`` on ``navigate_to_pose/_action/status`` (the action's
  status topic). The first goal UUID that appears after a submit is bound to it; any other UUID is
  ignored and counted (``stats().unknown_status``);
* cancel: ``action_msgs/srv/CancelGoal`` on ``navigate_to_pose/_action/cancel_goal``;
* pose: ``geometry_msgs/PoseWithCovarianceStamped`` on ``amcl_pose`` (or ``nav_msgs/Odometry`` with
  a fixed ``map <- odom`` transform). The robot counts as connected while poses keep arriving
  (``connection_timeout_s``) and, with ``liveliness_lease_s``, while DDS reports the pose writer
  alive (its participant's automatic liveliness: a killed process is lost within the lease, a
  starved one whose Python threads fall behind is not).

The executor spins on its own thread in its own ``rclpy`` context (its own domain id), so a ROS
failure never blocks the host; every received message is validated (finite numbers, the expected
frame) and a bad one is counted in ``stats().malformed`` and dropped.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ._book import GoalBook
from ._protocol import GOAL_STATUS_CODES, CancelResult, FramedPose, GoalState, NavGoal, SubmitResult

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]


class QoSConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    reliability: Reliability = "reliable"
    durability: Durability = "volatile"
    depth: int = Field(default=10, ge=1, le=1000)


class Ros2Config(BaseModel):
    """Topic names (relative names resolve in ``namespace``), frames and QoS of the Nav2 robot."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    domain_id: int | None = Field(default=None, ge=0, le=232, description="ROS_DOMAIN_ID (None: the env's)")
    namespace: str = Field(default="", max_length=100, pattern=r"^(/?[A-Za-z][A-Za-z0-9_]*)*$")
    node_name: str = Field(default="cogreal_bridge", pattern=r"^[A-Za-z][A-Za-z0-9_]*$")
    goal_topic: str = "goal_pose"
    status_topic: str = "navigate_to_pose/_action/status"
    cancel_service: str = "navigate_to_pose/_action/cancel_goal"
    pose_topic: str = "amcl_pose"
    pose_type: Literal["amcl", "odom"] = "amcl"
    map_frame: str = "map"
    odom_to_map: tuple[float, float, float] = Field(
        default=(0.0, 0.0, 0.0), description="x, y, yaw of odom in map (pose_type odom only)"
    )
    goal_qos: QoSConfig = QoSConfig()
    pose_qos: QoSConfig = QoSConfig(durability="transient_local", depth=1)
    connection_timeout_s: float = Field(
        default=1.5, gt=0.0, le=60.0, description="no pose for this long: connection lost"
    )
    liveliness_lease_s: float | None = Field(
        default=None,
        gt=0.0,
        le=60.0,
        description="request DDS AUTOMATIC liveliness with this lease on the pose topic (the robot's "
        "publisher must offer a lease at most this long); when its writer's lease lapses (the process "
        "is gone) the robot is lost at once, so connection_timeout_s can be lenient for a starved one",
    )
    accept_timeout_s: float = Field(
        default=10.0, gt=0.0, le=60.0, description="no status for a goal by then: rejected"
    )


def _qos(c: QoSConfig, lease_s: float | None = None) -> Any:
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    extra: dict[str, Any] = {}
    if lease_s is not None:
        extra = {
            "liveliness": LivelinessPolicy.AUTOMATIC,
            "liveliness_lease_duration": Duration(nanoseconds=int(lease_s * 1e9)),
        }
    return QoSProfile(
        **extra,
        history=HistoryPolicy.KEEP_LAST,
        depth=c.depth,
        reliability=ReliabilityPolicy.RELIABLE
        if c.reliability == "reliable"
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if c.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_from_matrix(T: Any) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation block of a 4x4 (or 3x3) matrix (Shepperd's method)."""
    m = [[float(T[i][j]) for j in range(3)] for i in range(3)]
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, 0.25 * s
    if m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2
        return 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s, (m[2][1] - m[1][2]) / s
    if m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2
        return (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s, (m[0][2] - m[2][0]) / s
    s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2
    return (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s, (m[1][0] - m[0][1]) / s


def matrix_from_pose(
    px: float, py: float, pz: float, qx: float, qy: float, qz: float, qw: float
) -> list[list[float]]:
    """The 4x4 ``T`` of a position and a unit quaternion (x, y, z, w)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError("not a rotation quaternion")
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), px],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), py],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), pz],
        [0.0, 0.0, 0.0, 1.0],
    ]


def uuid_hex(goal_info: Any) -> str:
    return bytes(int(b) for b in goal_info.goal_id.uuid).hex()


class Ros2Adapter(GoalBook):
    """A ``RobotAdapter`` for a Nav2 robot over ROS 2."""

    name = "ros2"

    def __init__(self, config: Ros2Config | None = None) -> None:
        super().__init__()
        self.config = config or Ros2Config()
        self._last_heard = -math.inf
        self._alive_writers = 0  # pose writers DDS reports alive (liveliness_lease_s only)
        self._awaiting: deque[tuple[str, float, float]] = deque()  # goal id, monotonic, ros seconds
        self._uuid_goal: dict[str, str] = {}
        self._goal_uuid: dict[str, str] = {}
        self._unknown: set[str] = set()
        self._sent: set[str] = set()
        self._thread: threading.Thread | None = None
        self._ctx: Any = None
        self._node: Any = None
        self._exec: Any = None
        self._closed = False

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        import rclpy
        from action_msgs.msg import GoalStatusArray
        from action_msgs.srv import CancelGoal
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_action_status_default
        from rclpy.signals import SignalHandlerOptions

        c = self.config
        self._ctx = Context()
        rclpy.init(context=self._ctx, domain_id=c.domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node(c.node_name, context=self._ctx, namespace=c.namespace or None)
        self._goal_pub = self._node.create_publisher(PoseStamped, c.goal_topic, _qos(c.goal_qos))
        self._node.create_subscription(
            GoalStatusArray, c.status_topic, self._on_status, qos_profile_action_status_default
        )
        pose_type = PoseWithCovarianceStamped if c.pose_type == "amcl" else Odometry
        self._node.create_subscription(
            pose_type,
            c.pose_topic,
            self._on_pose,
            _qos(c.pose_qos, c.liveliness_lease_s),
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_liveliness),
        )
        self._cancel_cli = self._node.create_client(CancelGoal, c.cancel_service)
        self._exec = SingleThreadedExecutor(context=self._ctx)
        self._exec.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="ros2-adapter", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._closed and self._ctx.ok():
                self._exec.spin_once(timeout_sec=0.05)
        except Exception:
            self._closed = True

    def close(self) -> None:
        import rclpy

        self._closed = True
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._exec is not None:
            self._exec.shutdown(timeout_sec=1.0)
        if self._node is not None:
            self._node.destroy_node()
        if self._ctx is not None and self._ctx.ok():
            rclpy.shutdown(context=self._ctx)

    # -- RobotAdapter ---------------------------------------------------------------------------
    def connected(self) -> bool:
        """Poses keep arriving and a navigator subscribes to the goal topic (a goal published before
        DDS has matched the two would be lost on the volatile goal topic)."""
        if self._closed or time.monotonic() - self._last_heard >= self.config.connection_timeout_s:
            return False
        if self.config.liveliness_lease_s is not None and self._alive_writers == 0:
            return False  # the pose writer's liveliness lease lapsed: its process is gone
        return bool(self._goal_pub.get_subscription_count() > 0)

    def pose(self) -> FramedPose | None:
        with self._lock:
            return self._pose

    def submit(self, goal: NavGoal) -> SubmitResult:
        from geometry_msgs.msg import PoseStamped

        with self._lock:
            refused = self._refuse_submit(goal, "robot", self.config.map_frame)
            if refused is not None:
                return refused
            msg = PoseStamped()
            now = self._node.get_clock().now()
            msg.header.stamp = now.to_msg()
            msg.header.frame_id = self.config.map_frame
            msg.pose.position.x = float(goal.x)
            msg.pose.position.y = float(goal.y)
            qx, qy, qz, qw = quaternion_from_yaw(goal.yaw)
            msg.pose.orientation.x, msg.pose.orientation.y = qx, qy
            msg.pose.orientation.z, msg.pose.orientation.w = qz, qw
            self._awaiting.append((goal.goal_id, time.monotonic(), now.nanoseconds * 1e-9))
            self._sent.add(goal.goal_id)
            self._goal_pub.publish(msg)
            return SubmitResult(
                goal_id=goal.goal_id, accepted=True, reason="sent on " + self.config.goal_topic
            )

    def cancel(self, goal_id: str) -> CancelResult:
        from action_msgs.srv import CancelGoal

        with self._lock:
            noop = self._cancel_noop(goal_id, goal_id in self._sent, "goal")
            if noop is not None:
                return noop
            uuid = self._goal_uuid.get(goal_id)
            if uuid is None:  # the navigator never announced it: forget it here
                self._awaiting = deque(a for a in self._awaiting if a[0] != goal_id)
                self._push(goal_id, GoalState.CANCELED, "cancelled before the navigator took it")
                return CancelResult(goal_id=goal_id, outcome="canceled")
            if not self.connected():
                return CancelResult(
                    goal_id=goal_id, outcome="not_connected", message="the robot is not connected"
                )
            req = CancelGoal.Request()
            req.goal_info.goal_id.uuid = list(bytes.fromhex(uuid))
            self._cancel_cli.call_async(req)  # the status topic reports CANCELING / CANCELED
            return CancelResult(goal_id=goal_id, outcome="canceling")

    def _sweep(self) -> None:
        now = time.monotonic()
        while self._awaiting and now - self._awaiting[0][1] > self.config.accept_timeout_s:
            gid, _, _ = self._awaiting.popleft()
            self._stats.rejected += 1
            self._push(gid, GoalState.REJECTED, "the navigator did not take the goal (no status)")
        if not self.connected():
            lost = set(self._lose(list(self._sent), "no pose from the robot"))
            self._awaiting = deque(a for a in self._awaiting if a[0] not in lost)

    # -- callbacks (executor thread) ------------------------------------------------------------

    def _on_liveliness(self, info: Any) -> None:
        with self._lock:
            self._alive_writers = int(info.alive_count)

    def _on_pose(self, msg: Any) -> None:
        c = self.config
        try:
            p = msg.pose.pose
            x, y = float(p.position.x), float(p.position.y)
            yaw = yaw_from_quaternion(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
            frame = str(msg.header.frame_id).lstrip("/")
            if c.pose_type == "odom":
                ox, oy, oyaw = c.odom_to_map
                x, y = (
                    ox + math.cos(oyaw) * x - math.sin(oyaw) * y,
                    oy + math.sin(oyaw) * x + math.cos(oyaw) * y,
                )
                yaw += oyaw
                frame = c.map_frame
            if frame != c.map_frame or not all(math.isfinite(v) for v in (x, y, yaw)):
                raise ValueError(f"pose in frame {frame!r} or not finite")
            pose = FramedPose(
                frame_id=c.map_frame,
                x=x,
                y=y,
                yaw=math.atan2(math.sin(yaw), math.cos(yaw)),
                stamp=time.monotonic(),
            )
        except (ValueError, AttributeError):
            with self._lock:
                self._stats.malformed += 1
            return
        with self._lock:
            self._pose = pose
            self._last_heard = pose.stamp

    def _on_status(self, msg: Any) -> None:
        with self._lock:
            for s in msg.status_list:
                try:
                    uuid = uuid_hex(s.goal_info)
                    code = int(s.status)
                    stamp = s.goal_info.stamp.sec + s.goal_info.stamp.nanosec * 1e-9
                except (ValueError, TypeError, AttributeError):
                    self._stats.malformed += 1
                    continue
                state = GOAL_STATUS_CODES.get(code)
                gid = self._uuid_goal.get(uuid)
                if gid is None:
                    if uuid in self._unknown:
                        continue
                    if state is not None and self._awaiting and stamp >= self._awaiting[0][2] - 0.5:
                        gid, _, _ = self._awaiting.popleft()
                        self._uuid_goal[uuid] = gid
                        self._goal_uuid[gid] = uuid
                    else:
                        self._unknown.add(uuid)
                        self._stats.unknown_status += 1
                        continue
                if state is None:
                    self._stats.malformed += 1
                    continue
                if self._finished(gid) or self._states.get(gid) == state:
                    continue
                self._push(gid, state, f"navigator status {code} ({state.value})")
