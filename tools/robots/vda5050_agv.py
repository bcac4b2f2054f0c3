"""A VDA 5050 (v2.0) AGV simulator over MQTT, the test and demo peer of ``tools.robots.vda5050``.

``python -m tools.robots.vda5050_agv --scene SCENE.json [--serial agv-1] [--time-scale K]``

It announces ``connection`` ONLINE (retained) with CONNECTIONBROKEN as its last will, takes
``order``s (drives through the released nodes at 0.40 m/s / 0.45 rad/s times ``--time-scale``),
``instantActions`` (``cancelOrder``, ``startPause``, ``stopPause``) and publishes ``state`` at
10 Hz and on every change. Faults over ``.../sim/fault``: ``abort`` (a FATAL error on the running
order), ``stall`` (stops moving), ``malformed`` (one broken state message), ``die`` (exits at once;
the broker then publishes the last will), ``none``; the fault it holds is echoed (retained) on
``.../sim/fault_state``, so a sender knows it took effect.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

from scene_model import SceneModel

from ._drive import DriveModel
from ._vda_models import InstantActions, Order, timestamp
from .vda5050 import VdaConfig


class AgvSim:
    def __init__(self, cfg: VdaConfig, start: tuple[float, float, float], time_scale: float) -> None:
        self.cfg = cfg
        self.drive = DriveModel(*start)
        self.time_scale = time_scale
        self.lock = threading.Lock()
        self.order_id = ""
        self.order_update = 0
        self.last_node = ""
        self.last_seq = 0
        self.nodes: list[dict[str, Any]] = []  # remaining (not yet reached) nodes
        self.edges: list[dict[str, Any]] = []
        self.actions: list[dict[str, Any]] = []
        self.errors: list[dict[str, Any]] = []
        self.paused = False
        self.fault = "none"
        self.headers = 0
        self.dirty = True
        self.abort_at: float | None = None

    def run(self) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        c = self.cfg
        cl = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"agv-{c.serial_number}-{os.getpid()}")
        will = self._connection("CONNECTIONBROKEN")
        cl.will_set(c.topic("connection"), will, qos=1, retain=True)
        cl.on_connect = self.on_connect
        cl.on_message = self.on_message
        self.client = cl
        cl.connect(c.host, c.port, keepalive=1)
        cl.loop_start()
        print("vda5050_agv ready", flush=True)
        last = time.monotonic()
        last_pub = 0.0
        while True:
            time.sleep(0.02)
            now = time.monotonic()
            dt = (now - last) * self.time_scale
            last = now
            with self.lock:
                self._step(dt)
                if self.dirty or now - last_pub > 0.1:
                    cl.publish(c.topic("state"), self._state(), qos=0)
                    self.dirty = False
                    last_pub = now

    def _connection(self, state: str) -> str:
        c = self.cfg
        return json.dumps(
            {
                "headerId": 0,
                "timestamp": timestamp(),
                "version": "2.0.0",
                "manufacturer": c.manufacturer,
                "serialNumber": c.serial_number,
                "connectionState": state,
            }
        )

    def on_connect(self, client: Any, _u: Any, _f: Any, _rc: Any, _p: Any = None) -> None:
        c = self.cfg
        client.subscribe([(c.topic("order"), 0), (c.topic("instantActions"), 0), (c.topic("sim/fault"), 0)])
        client.publish(c.topic("connection"), self._connection("ONLINE"), qos=1, retain=True)

    def on_message(self, _c: Any, _u: Any, msg: Any) -> None:
        try:
            data = json.loads(msg.payload)
        except ValueError:
            data = msg.payload.decode(errors="replace")
        with self.lock:
            if msg.topic.endswith("/sim/fault"):
                self._on_fault(str(data))
            elif msg.topic.endswith("/order"):
                self._on_order(Order.model_validate(data))
            elif msg.topic.endswith("/instantActions"):
                self._on_instant(InstantActions.model_validate(data))

    def _on_fault(self, f: str) -> None:
        if f == "die":
            os._exit(3)
        if f == "malformed":
            self.client.publish(self.cfg.topic("state"), '{"headerId": "x", "driving": 3}', qos=0)
            return
        self.fault = f
        if f == "abort" and self.nodes:
            self._abort()
        self.client.publish(self.cfg.topic("sim/fault_state"), json.dumps(f), qos=1, retain=True)

    def _abort(self) -> None:
        self.errors = [
            {
                "errorType": "navigationFailed",
                "errorLevel": "FATAL",
                "errorDescription": "the vehicle could not follow the edge",
                "errorReferences": [{"referenceKey": "orderId", "referenceValue": self.order_id}],
            }
        ]
        self.drive.stop()
        self.nodes, self.edges = [], []
        self.dirty = True

    def _on_order(self, o: Order) -> None:
        self.order_id, self.order_update = o.orderId, o.orderUpdateId
        self.errors, self.actions = [], []
        nodes = [n.model_dump() for n in o.nodes if n.released]
        self.edges = [e.model_dump() for e in o.edges if e.released]
        if nodes:  # the first node is where the vehicle stands
            self.last_node, self.last_seq = nodes[0]["nodeId"], nodes[0]["sequenceId"]
        self.nodes = nodes[1:]
        pts = [(n["nodePosition"]["x"], n["nodePosition"]["y"]) for n in self.nodes if n["nodePosition"]]
        theta = self.nodes[-1]["nodePosition"].get("theta") if self.nodes else None
        self.drive.follow(pts, theta)
        self.dirty = True
        if self.fault == "abort":
            self.abort_at = time.monotonic() + 1.0 / self.time_scale

    def _on_instant(self, ia: InstantActions) -> None:
        for a in ia.actions:
            if a.actionType == "cancelOrder":
                self.drive.stop()
                self.nodes, self.edges = [], []
            elif a.actionType == "startPause":
                self.paused = True
            elif a.actionType == "stopPause":
                self.paused = False
            self.actions.append(
                {"actionId": a.actionId, "actionType": a.actionType, "actionStatus": "FINISHED"}
            )
        self.dirty = True

    def _step(self, dt: float) -> None:
        if not self.nodes:
            return
        at = self.abort_at
        if at is not None and time.monotonic() >= at:
            self.abort_at = None
            self._abort()
            return
        if self.paused or self.fault == "stall":
            return
        before = len(self.drive.points)
        done = self.drive.step(dt)
        reached = before - len(self.drive.points)
        for _ in range(reached):
            if len(self.nodes) == 1 and not done:
                break  # the goal node is traversed only once the vehicle also has its theta (still turning)
            self._traverse()
        if done:
            while self.nodes:
                self._traverse()
            self.edges = []
            self.dirty = True

    def _traverse(self) -> None:
        n = self.nodes.pop(0)
        self.last_node, self.last_seq = n["nodeId"], n["sequenceId"]
        if self.edges:
            self.edges.pop(0)
        self.dirty = True

    def _state(self) -> str:
        self.headers += 1
        c = self.cfg
        d = self.drive
        return json.dumps(
            {
                "headerId": self.headers,
                "timestamp": timestamp(),
                "version": "2.0.0",
                "manufacturer": c.manufacturer,
                "serialNumber": c.serial_number,
                "orderId": self.order_id,
                "orderUpdateId": self.order_update,
                "lastNodeId": self.last_node,
                "lastNodeSequenceId": self.last_seq,
                "nodeStates": [
                    {"nodeId": n["nodeId"], "sequenceId": n["sequenceId"], "released": True}
                    for n in self.nodes
                ],
                "edgeStates": [
                    {"edgeId": e["edgeId"], "sequenceId": e["sequenceId"], "released": True}
                    for e in self.edges
                ],
                "agvPosition": {
                    "x": d.x,
                    "y": d.y,
                    "theta": d.yaw,
                    "mapId": c.map_id,
                    "positionInitialized": True,
                },
                "velocity": {"vx": 0.0, "vy": 0.0, "omega": 0.0},
                "driving": bool(self.nodes) and not self.paused and self.fault != "stall",
                "paused": self.paused,
                "actionStates": self.actions[-20:],
                "errors": self.errors,
                "batteryState": {"batteryCharge": 80.0, "charging": False},
                "operatingMode": "AUTOMATIC",
                "safetyState": {"eStop": "NONE", "fieldViolation": False},
                "loads": [],
                "information": [],
            }
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="vda5050_agv", description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--scene", type=Path, default=None, help="Scene Model JSON (the start pose)")
    ap.add_argument("--start", type=float, nargs=3, default=None, metavar=("X", "Y", "THETA"))
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=1883)
    ap.add_argument("--manufacturer", default="cogreal")
    ap.add_argument("--serial", default="agv-1")
    ap.add_argument("--time-scale", type=float, default=1.0)
    a = ap.parse_args(argv)
    if not (0.0 < a.time_scale <= 100.0 and math.isfinite(a.time_scale)):
        ap.error("--time-scale must be in (0, 100]")
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    if a.start:
        start = (a.start[0], a.start[1], a.start[2])
    elif a.scene is not None:
        r = SceneModel.model_validate_json(a.scene.read_text()).robot
        if r is not None:
            start = (r.position[0], r.position[1], r.yaw)
    cfg = VdaConfig(host=a.host, port=a.port, manufacturer=a.manufacturer, serial_number=a.serial)
    AgvSim(cfg, start, a.time_scale).run()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
