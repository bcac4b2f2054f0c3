"""The VDA 5050 AGV simulator keeps an order's goal node until it also has the node's ``theta``.

VDA 5050 makes a node's ``theta`` part of reaching it. The simulator once reported the order finished
(empty node states, ``lastNodeId`` the goal node) as soon as it reached the goal *position*, while it was
still turning to face the goal: the host took the arrival, and the benchmark's arrival frame, at the
approach heading. These tests connect the simulator (``AgvSim``) and the host adapter (``VdaAdapter``)
in process, message for message (the order JSON the adapter publishes, the state JSON the simulator
publishes), without a broker, and check that the adapter reports success only once the vehicle's heading
is the goal's: they fail on the simulator before that fix.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import pytest

from tools._robot import wrap_angle
from tools.robots import GoalState
from tools.robots._protocol import NavGoal
from tools.robots._vda_models import Order
from tools.robots.vda5050 import VdaAdapter, VdaConfig
from tools.robots.vda5050_agv import AgvSim


@dataclass
class _Msg:
    topic: str
    payload: bytes


class _Wire:
    """Stands in for the MQTT client on both sides: records what is published."""

    def __init__(self) -> None:
        self.sent: list[_Msg] = []

    def publish(self, topic: str, payload: str, qos: int = 0, retain: bool = False) -> None:
        self.sent.append(_Msg(topic, payload.encode()))


def _pair(start: tuple[float, float, float]) -> tuple[VdaAdapter, AgvSim, _Wire]:
    cfg = VdaConfig(serial_number="theta-1")
    adapter = VdaAdapter(cfg)
    wire = _Wire()
    adapter._client = wire  # the adapter publishes its order here instead of to a broker
    sim = AgvSim(cfg, start, time_scale=1.0)
    sim.client = wire
    online = {
        "headerId": 0,
        "timestamp": "2026-12-24T00:00:00.00Z",
        "version": "2.0.0",
        "manufacturer": cfg.manufacturer,
        "serialNumber": cfg.serial_number,
        "connectionState": "ONLINE",
    }
    adapter._on_message(None, None, _Msg(cfg.topic("connection"), json.dumps(online).encode()))
    _deliver_state(adapter, sim)
    assert adapter.connected() and adapter.pose() is not None
    return adapter, sim, wire


def _deliver_state(adapter: VdaAdapter, sim: AgvSim) -> dict[str, Any]:
    raw = sim._state()
    adapter._on_message(None, None, _Msg(adapter.config.topic("state"), raw.encode()))
    state: dict[str, Any] = json.loads(raw)
    return state


def _drive(
    goal: NavGoal, start: tuple[float, float, float]
) -> tuple[list[tuple[dict[str, Any], bool]], AgvSim]:
    """Submit ``goal``, step the vehicle 50 ms at a time until the adapter reports success; every
    state it published with whether the adapter had declared the goal succeeded after it."""
    adapter, sim, wire = _pair(start)
    assert adapter.submit(goal).accepted
    order = [m for m in wire.sent if m.topic.endswith("/order")][-1]
    sim._on_order(Order.model_validate_json(order.payload))
    trace: list[tuple[dict[str, Any], bool]] = []
    succeeded = False
    for _ in range(4000):  # 200 simulated seconds at most
        sim._step(0.05)
        state = _deliver_state(adapter, sim)
        succeeded = succeeded or any(
            u.goal_id == goal.goal_id and u.state is GoalState.SUCCEEDED for u in adapter.drain()
        )
        trace.append((state, succeeded))
        if succeeded:
            break
    assert succeeded, "the order never finished"
    return trace, sim


def _heading_error(state: dict[str, Any], yaw: float) -> float:
    return abs(wrap_angle(state["agvPosition"]["theta"] - yaw))


@pytest.mark.parametrize(
    ("path", "yaw"),
    [((), math.pi / 2), ((), -2.5), (((0.6, 0.4),), math.pi), (((0.5, 0.0), (1.0, 0.5)), -math.pi / 2)],
)
def test_goal_node_is_kept_until_the_vehicle_has_its_theta(
    path: tuple[tuple[float, float], ...], yaw: float
) -> None:
    goal = NavGoal(goal_id="g-theta", x=1.2, y=0.6, yaw=yaw, path=path)
    trace, sim = _drive(goal, (0.0, 0.0, 0.0))
    final, _ = trace[-1]
    # success is reported only at the goal's heading (the order's allowedDeviationTheta is 0.1 rad)
    assert _heading_error(final, yaw) <= 0.1
    assert math.hypot(final["agvPosition"]["x"] - goal.x, final["agvPosition"]["y"] - goal.y) < 1e-6
    assert final["nodeStates"] == [] and final["lastNodeId"] == f"g-theta-n{len(path) + 1}"
    # the vehicle did stand at the goal position while still turning: the goal node was still pending
    # then, and the vehicle was still driving (the case the old simulator reported as finished)
    turning = [
        s
        for s, done in trace
        if math.hypot(s["agvPosition"]["x"] - goal.x, s["agvPosition"]["y"] - goal.y) < 1e-6
        and _heading_error(s, yaw) > 0.1
    ]
    assert turning, "the approach already faced the goal heading: the case is not exercised"
    for s in turning:
        assert [n["nodeId"] for n in s["nodeStates"]] == [f"g-theta-n{len(path) + 1}"]
        assert s["driving"] is True
        assert s["lastNodeId"] != f"g-theta-n{len(path) + 1}"
    assert not any(done for s, done in trace if _heading_error(s, yaw) > 0.1)
    assert abs(wrap_angle(sim.drive.yaw - yaw)) < 1e-9


def test_via_nodes_are_traversed_as_they_are_reached() -> None:
    """The fix holds back only the goal node: via nodes leave the node states when reached."""
    goal = NavGoal(goal_id="g-via", x=1.0, y=1.0, yaw=0.0, path=((1.0, 0.0),))
    trace, _ = _drive(goal, (0.0, 0.0, 0.0))
    at_via = [s for s, _ in trace if math.hypot(s["agvPosition"]["x"] - 1.0, s["agvPosition"]["y"]) < 1e-6]
    assert at_via
    assert any(
        s["lastNodeId"] == "g-via-n1" and [n["nodeId"] for n in s["nodeStates"]] == ["g-via-n2"]
        for s in at_via
    )
