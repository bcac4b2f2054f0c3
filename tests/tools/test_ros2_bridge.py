"""The ROS 2 adapter against a Nav2-like robot peer in another process, over real DDS."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy", reason="rclpy (the ros extra: ros-kilted-rclpy wheels) is not installed")

from scene_model import open_store  # noqa: E402
from tools import ToolContext  # noqa: E402
from tools._events import WallClock  # noqa: E402
from tools.robots import AdapterGateway, GatewayConfig, GoalState  # noqa: E402
from tools.robots.ros2 import Ros2Adapter, Ros2Config  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))

from robot_peers import (  # noqa: E402
    domain_id,
    drive_through_the_door,
    nothing_new_for_a_lost_robot,
    release,
    spawn,
    wait_for,
    wall_room,
)
from scene_fixture import FAST  # noqa: E402

SCALE = 4.0  # slow enough that the pose trail is sampled densely under load


@pytest.fixture
def peer(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], int, Path]]:
    scene = tmp_path / "scene.json"
    scene.write_text(wall_room().model_dump_json())
    dom = domain_id()
    proc = spawn(
        "tools.robots.ros2_peer", "--scene", str(scene), "--domain-id", str(dom), "--time-scale", str(SCALE)
    )
    try:
        yield proc, dom, tmp_path
    finally:
        proc.kill()
        proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()


@pytest.fixture
def bridge(
    peer: tuple[subprocess.Popen[str], int, Path],
) -> Iterator[tuple[ToolContext, AdapterGateway, Ros2Adapter, subprocess.Popen[str]]]:
    proc, dom, tmp = peer
    adapter = Ros2Adapter(
        Ros2Config(domain_id=dom, connection_timeout_s=10.0, accept_timeout_s=20.0, liveliness_lease_s=1.0)
    )  # silence is lenient under load; a killed peer is found by its DDS liveliness lease
    adapter.start()
    store = open_store(f"sqlite:///{tmp / 'r.db'}")
    store.publish(wall_room())
    gw = AdapterGateway(adapter, GatewayConfig(time_scale=SCALE))
    ctx = ToolContext(store, FAST, robot=gw, clock=WallClock())
    try:
        assert wait_for(adapter.connected, 120.0), "the peer never published a pose"
        yield ctx, gw, adapter, proc
    finally:
        adapter.close()
        store.close()


def _fault(dom: int, what: str) -> None:
    """Tell the peer ``what`` and wait until it echoes it on ``peer/fault_state`` (the fault and the goal
    are separate topics: a goal sent right after a fault may otherwise reach the peer first)."""
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    c = Context()
    rclpy.init(context=c, domain_id=dom)
    n = rclpy.create_node("fault_sender", context=c)
    pub = n.create_publisher(String, "peer/fault", 10)
    held: list[str] = []
    qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    n.create_subscription(String, "peer/fault_state", lambda m: held.append(m.data), qos)
    ex = SingleThreadedExecutor(context=c)
    ex.add_node(n)
    try:
        end = time.monotonic() + 60
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        sent = -1.0
        while (not held or held[-1] != what) and time.monotonic() < end:
            if time.monotonic() - sent > 2.0:  # again, until the peer says it holds it
                pub.publish(String(data=what))
                sent = time.monotonic()
            ex.spin_once(timeout_sec=0.05)
        assert held and held[-1] == what, f"the peer never confirmed the fault {what!r}: {held}"
    finally:
        n.destroy_node()
        rclpy.shutdown(context=c)


def test_goal_through_the_door_arrives_over_ros2(
    bridge: tuple[ToolContext, AdapterGateway, Ros2Adapter, subprocess.Popen[str]],
) -> None:
    ctx, gw, _adapter, _ = bridge
    mid = release(ctx, point=[6.0, 4.0, 0.0])
    drive_through_the_door(ctx, gw, mid, FAST.safety.robot_radius_m - 0.01)


def test_cancel_and_noop_and_unknown_status(
    bridge: tuple[ToolContext, AdapterGateway, Ros2Adapter, subprocess.Popen[str]],
) -> None:
    ctx, gw, adapter, _ = bridge
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status == "running", 60.0, tick=ctx.advance)
    assert gw.cancel(mid, ctx.clock.now()) == [mid]
    gid = gw._missions[mid].goal_ids[-1]
    assert wait_for(lambda: adapter._states.get(gid) is GoalState.CANCELED, 10.0, tick=ctx.advance)
    assert gw.mission(mid).status == "cancelled"
    noop = adapter.cancel(gid)
    assert noop.outcome == "already_finished"
    assert adapter.cancel("never-sent").outcome == "unknown_goal"
    # a status for a goal this host never sent is ignored and counted
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from rclpy.context import Context
    from rclpy.qos import qos_profile_action_status_default

    before = adapter.stats().unknown_status
    c = Context()
    rclpy.init(context=c, domain_id=adapter.config.domain_id)
    n = rclpy.create_node("stranger", context=c)
    pub = n.create_publisher(
        GoalStatusArray, "navigate_to_pose/_action/status", qos_profile_action_status_default
    )
    arr = GoalStatusArray()
    st = GoalStatus()
    st.goal_info.goal_id.uuid = list(range(16))
    st.status = 2
    arr.status_list.append(st)
    try:
        assert wait_for(
            lambda: (pub.publish(arr), adapter.stats().unknown_status > before)[1], 10.0, step=0.2
        )
    finally:
        n.destroy_node()
        rclpy.shutdown(context=c)
    assert [m.mission_id for m in gw.missions()] == [mid]


def test_abort_is_the_robots_failure(
    bridge: tuple[ToolContext, AdapterGateway, Ros2Adapter, subprocess.Popen[str]],
) -> None:
    ctx, gw, adapter, _ = bridge
    _fault(adapter.config.domain_id or 0, "abort")
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status in ("failed", "arrived"), 60.0, tick=ctx.advance)
    m = gw.mission(mid)
    assert m.status == "failed" and m.cause == "aborted" and "[robot]" in m.message


def test_peer_killed_mid_goal_is_connection_lost(
    bridge: tuple[ToolContext, AdapterGateway, Ros2Adapter, subprocess.Popen[str]],
) -> None:
    ctx, gw, adapter, proc = bridge
    mid = release(ctx, object_id=1)
    assert wait_for(lambda: gw.mission(mid).status == "running", 60.0, tick=ctx.advance)
    assert adapter.config.connection_timeout_s >= 10.0  # not silence: the lapsed liveliness lease
    proc.kill()
    t0 = time.monotonic()
    assert wait_for(lambda: gw.mission(mid).status == "failed", 5.0, tick=ctx.advance)
    assert time.monotonic() - t0 < 2.0 + 0.2
    assert gw.mission(mid).cause == "connection_lost"
    nothing_new_for_a_lost_robot(ctx, gw)
