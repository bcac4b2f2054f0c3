"""VDA 5050 (v2.0) adapter: drives an AGV / AMR over MQTT (paho-mqtt, any broker; Mosquitto here).

Topics are ``{interface}/{major}/{manufacturer}/{serialNumber}/{order|instantActions|state|connection}``
(``uagv/v2/...``). A goal becomes one ``order`` (``orderId`` = the goal id, ``orderUpdateId`` 0) whose
nodes are the AGV's position, the host's planned via points and the goal (with ``theta`` and
``allowedDeviationXY``), joined by released edges (node sequence ids even, edge ids odd, as the
standard numbers them). Cancel is an ``instantActions`` ``cancelOrder``; ``stop`` / ``resume`` send
``startPause`` / ``stopPause``. Progress is read from ``state``: the first state naming the order
acknowledges it, ``driving`` means executing, an order whose node and edge states are empty with
``lastNodeId`` the goal node succeeded, a FATAL error or a FAILED action aborts it, a FINISHED
``cancelOrder`` cancels it. ``connection`` (ONLINE / OFFLINE / CONNECTIONBROKEN: the vehicle's last
will, retained on the broker) and the age of the last state decide ``connected()``. Every received
message is validated against the typed models; a malformed one is logged, counted
(``stats().malformed``) and dropped; a state for an order this host never sent is counted
(``stats().unknown_status``).
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import time
import uuid
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ._book import GoalBook
from ._protocol import CancelResult, FramedPose, GoalState, NavGoal, SubmitResult
from ._vda_models import (
    Action,
    ActionParameter,
    Connection,
    Edge,
    InstantActions,
    Node,
    NodePosition,
    Order,
    State,
    timestamp,
)

log = logging.getLogger(__name__)


class VdaConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(default=1883, ge=1, le=65535)
    username: str | None = None
    password: str | None = None
    tls: bool = False
    interface: str = Field(default="uagv", pattern=r"^[A-Za-z0-9_-]+$")
    major_version: str = Field(default="v2", pattern=r"^v[0-9]+$")
    manufacturer: str = Field(default="cogreal", pattern=r"^[A-Za-z0-9_.-]+$")
    serial_number: str = Field(default="agv-1", pattern=r"^[A-Za-z0-9_.-]+$")
    map_id: str = "map"
    keepalive_s: int = Field(default=5, ge=1, le=600)
    state_timeout_s: float = Field(
        default=1.5, gt=0.0, le=600.0, description="no state for this long: connection lost"
    )
    max_payload_bytes: int = Field(default=1_000_000, ge=1024)

    def topic(self, name: str) -> str:
        return f"{self.interface}/{self.major_version}/{self.manufacturer}/{self.serial_number}/{name}"


class _Order:
    def __init__(self, goal: NavGoal, last_node: str) -> None:
        self.goal = goal
        self.last_node = last_node
        self.cancel_action: str | None = None


class VdaAdapter(GoalBook):
    """A ``RobotAdapter`` for a VDA 5050 vehicle."""

    name = "vda5050"

    def __init__(self, config: VdaConfig | None = None) -> None:
        super().__init__()
        self.config = config or VdaConfig()
        self._orders: dict[str, _Order] = {}
        self._unknown: set[str] = set()
        self._last_state = -math.inf
        self._online = False
        self._header_ids: dict[str, itertools.count[int]] = {}
        self._client: Any = None
        self.last_state: State | None = None

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        c = self.config
        cl = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"cogreal-master-{uuid.uuid4().hex[:8]}")
        if c.username is not None:
            cl.username_pw_set(c.username, c.password)
        if c.tls:
            cl.tls_set()
        cl.on_connect = self._on_connect
        cl.on_message = self._on_message
        cl.reconnect_delay_set(min_delay=1, max_delay=5)
        self._client = cl
        cl.connect_async(c.host, c.port, keepalive=c.keepalive_s)
        cl.loop_start()

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            self._client.loop_stop()

    def _on_connect(self, client: Any, _ud: Any, _flags: Any, rc: Any, _props: Any = None) -> None:
        if getattr(rc, "is_failure", False):
            log.warning("vda5050: broker refused the connection: %s", rc)
            return
        client.subscribe(self.config.topic("state"), qos=0)
        client.subscribe(self.config.topic("connection"), qos=1)

    # -- RobotAdapter ---------------------------------------------------------------------------
    def connected(self) -> bool:
        return self._online and time.monotonic() - self._last_state < self.config.state_timeout_s

    def pose(self) -> FramedPose | None:
        with self._lock:
            return self._pose

    def _header(self, topic: str) -> dict[str, Any]:
        counter = self._header_ids.setdefault(topic, itertools.count(0))
        return {
            "headerId": next(counter),
            "timestamp": timestamp(),
            "manufacturer": self.config.manufacturer,
            "serialNumber": self.config.serial_number,
        }

    def order_for(self, goal: NavGoal, start: tuple[float, float] | None) -> Order:
        """The VDA 5050 order of a goal: start node, via nodes, goal node, released edges."""
        c = self.config
        pts: list[tuple[float, float, float | None]] = []
        if start is not None:
            pts.append((start[0], start[1], None))
        pts += [(x, y, None) for x, y in goal.path]
        pts.append((goal.x, goal.y, goal.yaw))
        nodes: list[Node] = []
        edges: list[Edge] = []
        for k, (x, y, th) in enumerate(pts):
            last = k == len(pts) - 1
            nodes.append(
                Node(
                    nodeId=f"{goal.goal_id}-n{k}",
                    sequenceId=2 * k,
                    nodePosition=NodePosition(
                        x=x,
                        y=y,
                        theta=th,
                        allowedDeviationXY=goal.tolerance_m if last else 0.5,
                        allowedDeviationTheta=0.1 if last else None,
                        mapId=c.map_id,
                    ),
                )
            )
            if k:
                edges.append(
                    Edge(
                        edgeId=f"{goal.goal_id}-e{k}",
                        sequenceId=2 * k - 1,
                        startNodeId=nodes[k - 1].nodeId,
                        endNodeId=nodes[k].nodeId,
                    )
                )
        return Order(**self._header("order"), orderId=goal.goal_id, orderUpdateId=0, nodes=nodes, edges=edges)

    def submit(self, goal: NavGoal) -> SubmitResult:
        with self._lock:
            refused = self._refuse_submit(goal, "vehicle", self.config.map_id)
            if refused is not None:
                return refused
            p = self._pose
            order = self.order_for(goal, None if p is None else (p.x, p.y))
            self._orders[goal.goal_id] = _Order(goal, order.nodes[-1].nodeId)
            self._client.publish(self.config.topic("order"), order.model_dump_json(exclude_none=True), qos=0)
            return SubmitResult(
                goal_id=goal.goal_id, accepted=True, reason=f"order with {len(order.nodes)} nodes"
            )

    def _instant(self, action_type: str, params: dict[str, str] | None = None) -> str:
        aid = f"{action_type}-{uuid.uuid4().hex[:10]}"
        msg = InstantActions(
            **self._header("instantActions"),
            actions=[
                Action(
                    actionType=action_type,
                    actionId=aid,
                    blockingType="HARD",
                    actionParameters=[ActionParameter(key=k, value=v) for k, v in (params or {}).items()],
                )
            ],
        )
        self._client.publish(
            self.config.topic("instantActions"), msg.model_dump_json(exclude_none=True), qos=0
        )
        return aid

    def cancel(self, goal_id: str) -> CancelResult:
        with self._lock:
            o = self._orders.get(goal_id)
            noop = self._cancel_noop(goal_id, o is not None, "order")
            if noop is not None:
                return noop
            assert o is not None
            if not self.connected():
                return CancelResult(
                    goal_id=goal_id, outcome="not_connected", message="the vehicle is not connected"
                )
            o.cancel_action = self._instant("cancelOrder")
            self._push(goal_id, GoalState.CANCELING, "cancelOrder sent")
            return CancelResult(goal_id=goal_id, outcome="canceling")

    def pause(self, paused: bool) -> str:
        """Stop (``startPause``) or resume (``stopPause``) the vehicle without dropping the order."""
        return self._instant("startPause" if paused else "stopPause")

    def _sweep(self) -> None:
        if not self.connected():
            self._lose(list(self._orders), "no state / connection from the vehicle")

    # -- receipt --------------------------------------------------------------------------------
    def _on_message(self, _client: Any, _ud: Any, msg: Any) -> None:
        try:
            if len(msg.payload) > self.config.max_payload_bytes:
                raise ValueError(f"payload of {len(msg.payload)} bytes")
            data = json.loads(msg.payload)
            if msg.topic.endswith("/connection"):
                self._on_connection(Connection.model_validate(data))
            else:
                self._on_state(State.model_validate(data))
        except (ValueError, ValidationError, UnicodeDecodeError) as exc:
            with self._lock:
                self._stats.malformed += 1
            log.warning("vda5050: dropped a malformed message on %s: %s", msg.topic, str(exc)[:200])

    def _on_connection(self, c: Connection) -> None:
        with self._lock:
            self._online = c.connectionState == "ONLINE"

    def _on_state(self, s: State) -> None:
        now = time.monotonic()
        with self._lock:
            self.last_state = s
            self._last_state = now
            self._online = True
            if s.agvPosition is not None and s.agvPosition.positionInitialized:
                p = s.agvPosition
                self._pose = FramedPose(
                    frame_id=p.mapId or self.config.map_id, x=p.x, y=p.y, yaw=p.theta, stamp=now
                )
            gid = s.orderId
            if not gid:
                return
            o = self._orders.get(gid)
            if o is None:
                if gid not in self._unknown:
                    self._unknown.add(gid)
                    self._stats.unknown_status += 1
                return
            if self._finished(gid):
                return
            if gid not in self._states:
                self._push(gid, GoalState.ACCEPTED, "order acknowledged in state")
            fatal = [e for e in s.errors if e.errorLevel == "FATAL"]
            failed = [a for a in s.actionStates if a.actionStatus == "FAILED"]
            if o.cancel_action is not None and any(
                a.actionId == o.cancel_action and a.actionStatus == "FINISHED" for a in s.actionStates
            ):
                self._push(gid, GoalState.CANCELED, "cancelOrder finished")
            elif fatal or failed:
                why = (
                    fatal[0].errorDescription or fatal[0].errorType
                    if fatal
                    else f"action {failed[0].actionId} failed"
                )
                self._push(gid, GoalState.ABORTED, f"the vehicle reported: {why}")
            elif not s.nodeStates and not s.edgeStates and s.lastNodeId == o.last_node and not s.driving:
                self._push(gid, GoalState.SUCCEEDED, f"reached node {s.lastNodeId}")
            elif s.driving and self._states.get(gid) is not GoalState.EXECUTING and o.cancel_action is None:
                self._push(gid, GoalState.EXECUTING, "driving")
