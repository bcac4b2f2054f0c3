"""The VDA 5050 adapter against the AGV simulator in another process, over the real Mosquitto broker."""

from __future__ import annotations

import itertools
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from scene_model import open_store
from tools import ToolContext
from tools._events import WallClock
from tools.robots import AdapterGateway, GatewayConfig, GoalState
from tools.robots.vda5050 import VdaAdapter, VdaConfig

sys.path.insert(0, str(Path(__file__).parent))

from robot_peers import (
    drive_through_the_door,
    nothing_new_for_a_lost_robot,
    release,
    spawn,
    wait_for,
    wall_room,
)
from scene_fixture import FAST

SCALE = 4.0  # slow enough that the pose trail is sampled densely under load
_N = itertools.count()


def _broker() -> bool:
    try:
        with socket.create_connection(("127.0.0.1", 1883), timeout=1.0):
            return True
    except OSError:
        return False


pytestmark = pytest.mark.skipif(not _broker(), reason="no MQTT broker (Mosquitto) on 127.0.0.1:1883")

Bridge = tuple[ToolContext, AdapterGateway, VdaAdapter, subprocess.Popen[str]]


@pytest.fixture
def bridge(tmp_path: Path) -> Iterator[Bridge]:
    pytest.importorskip("paho.mqtt", reason="paho-mqtt is not installed")
    serial = f"agv-{os.getpid()}-{next(_N)}"
    scene = tmp_path / "scene.json"
    scene.write_text(wall_room().model_dump_json())
    proc = spawn(
        "tools.robots.vda5050_agv", "--scene", str(scene), "--serial", serial, "--time-scale", str(SCALE)
    )
    adapter = VdaAdapter(VdaConfig(serial_number=serial, state_timeout_s=10.0))  # lenient under load
    adapter.start()
    store = open_store(f"sqlite:///{tmp_path / 'v.db'}")
    store.publish(wall_room())
    gw = AdapterGateway(adapter, GatewayConfig(time_scale=SCALE))
    ctx = ToolContext(store, FAST, robot=gw, clock=WallClock())
    try:
        assert wait_for(adapter.connected, 120.0), "the AGV simulator never published a state"
        yield ctx, gw, adapter, proc
    finally:
        import paho.mqtt.publish as publish

        proc.kill()
        proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()
        adapter.close()
        store.close()
        for t in ("connection", "sim/fault_state"):  # clear the will and the fault echo
            publish.single(adapter.config.topic(t), b"", retain=True, hostname="127.0.0.1")


def _fault(adapter: VdaAdapter, what: str) -> None:
    """Tell the AGV ``what``; for a fault it holds, wait until it echoes it on ``sim/fault_state`` (the
    fault and the order are separate topics: an order sent right after a fault may otherwise come first)."""
    import threading

    import paho.mqtt.client as mqtt
    import paho.mqtt.publish as publish
    from paho.mqtt.enums import CallbackAPIVersion

    if what == "malformed":  # an instant reply, nothing held
        publish.single(adapter.config.topic("sim/fault"), json.dumps(what), hostname="127.0.0.1")
        return
    held = threading.Event()
    cl = mqtt.Client(CallbackAPIVersion.VERSION2)
    cl.on_connect = lambda c, *_: c.subscribe(adapter.config.topic("sim/fault_state"), qos=1)
    cl.on_message = lambda _c, _u, m: held.set() if m.payload and json.loads(m.payload) == what else None
    cl.connect("127.0.0.1", 1883)
    cl.loop_start()
    try:
        end = time.monotonic() + 60
        while not held.is_set() and time.monotonic() < end:
            publish.single(adapter.config.topic("sim/fault"), json.dumps(what), hostname="127.0.0.1")
            held.wait(2.0)  # again, until the vehicle says it holds it
        assert held.is_set(), f"the AGV never confirmed the fault {what!r}"
    finally:
        cl.loop_stop()
        cl.disconnect()


def test_order_from_the_planned_path_arrives(bridge: Bridge) -> None:
    ctx, gw, adapter, _ = bridge
    mid = release(ctx, point=[6.0, 4.0, 0.0])
    wp = gw.mission(mid).waypoints[0]
    order = adapter.order_for(gw._goal(gw._missions[mid], 0, wp, wp.pose), (1.0, 1.0))
    assert [n.sequenceId for n in order.nodes] == list(range(0, 2 * len(order.nodes), 2))
    assert [e.sequenceId for e in order.edges] == list(range(1, 2 * len(order.nodes) - 1, 2))
    assert len(order.nodes) == len(wp.path) + 2 and order.nodes[-1].nodePosition is not None
    drive_through_the_door(ctx, gw, mid, FAST.safety.robot_radius_m - 0.01)


def test_cancel_noop_unknown_and_malformed_state(bridge: Bridge) -> None:
    ctx, gw, adapter, _ = bridge
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status == "running", 60.0, tick=ctx.advance)
    assert gw.cancel(mid, ctx.clock.now()) == [mid]
    gid = gw._missions[mid].goal_ids[-1]
    assert wait_for(lambda: adapter._states.get(gid) is GoalState.CANCELED, 10.0, tick=ctx.advance)
    assert gw.mission(mid).status == "cancelled"
    assert adapter.cancel(gid).outcome == "already_finished"
    assert adapter.cancel("never-sent").outcome == "unknown_goal"
    # a malformed state is counted and dropped; the adapter keeps working
    before = adapter.stats().malformed
    _fault(adapter, "malformed")
    assert wait_for(lambda: adapter.stats().malformed > before, 5.0)
    # a state for an order this host never sent is ignored and counted
    import paho.mqtt.publish as publish

    assert adapter.last_state is not None
    stranger = adapter.last_state.model_dump() | {"orderId": "someone-elses-order", "headerId": 10**6}
    u0 = adapter.stats().unknown_status
    publish.single(adapter.config.topic("state"), json.dumps(stranger), hostname="127.0.0.1")
    assert wait_for(lambda: adapter.stats().unknown_status > u0, 5.0)
    again = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(again).status in ("arrived", "failed"), 60.0, tick=ctx.advance)
    assert gw.mission(again).status == "arrived"


def test_fatal_error_is_the_robots_abort(bridge: Bridge) -> None:
    ctx, gw, adapter, _ = bridge
    _fault(adapter, "abort")
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status in ("failed", "arrived"), 60.0, tick=ctx.advance)
    m = gw.mission(mid)
    assert m.status == "failed" and m.cause == "aborted" and "[robot]" in m.message


def test_vehicle_killed_mid_order_is_connection_lost(bridge: Bridge) -> None:
    ctx, gw, adapter, proc = bridge
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status == "running", 60.0, tick=ctx.advance)
    assert adapter.config.state_timeout_s >= 10.0  # not silence: the broker's last will of the vehicle
    proc.kill()
    t0 = time.monotonic()
    assert wait_for(lambda: gw.mission(mid).status == "failed", 5.0, tick=ctx.advance)
    assert time.monotonic() - t0 < 2.2
    assert gw.mission(mid).cause == "connection_lost"
    assert not adapter.connected()
    nothing_new_for_a_lost_robot(ctx, gw)
