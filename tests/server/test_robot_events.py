"""The robot's pose on /v1/events: 'robot' events at a bounded rate, never replayed, for every token
that may open the stream, only when asked for (``robot=true``)."""

from __future__ import annotations

import itertools
import math
import threading
from pathlib import Path

import httpx
import pytest
from live_http import wait_until
from scene_fixture import publish
from server_fixture import OPERATOR, VIEWER, Live, sse_events

from scene_model import open_store
from server._robot_feed import RobotPoseFeed
from tools import Pose2D, SearchConfig, SimClock, ToolConfig, ToolContext


@pytest.fixture
def ctx(tmp_path: Path) -> ToolContext:
    store = open_store(f"sqlite:///{tmp_path / 'feed.db'}")
    publish(store, 2)
    c = ToolContext(store, ToolConfig(search=SearchConfig(embeddings=False)))
    c.view()  # the view loads and the robot gets its start pose
    return c


def _robot_events(feed: RobotPoseFeed) -> list[dict[str, object]]:
    got: list[dict[str, object]] = []
    feed.subscribe(lambda e: got.append({"t": e.timestamp, **e.data}))
    return got


def test_a_drive_is_sampled_at_most_max_hz_and_its_last_pose_is_sent(ctx: ToolContext) -> None:
    assert isinstance(ctx.clock, SimClock)
    feed = RobotPoseFeed(ctx, max_hz=5.0)
    got = _robot_events(feed)
    assert feed.tick() and len(got) == 1  # the start pose
    assert not feed.tick()  # nothing moved: nothing sent
    # drive 2 m along x in 4 s, ticking at 20 Hz (the server's tick_s = 0.05)
    start = ctx.robot.pose()
    assert start is not None
    for i in range(1, 81):
        ctx.clock.advance(0.05)
        ctx.robot.set_pose(Pose2D(x=start.x + 2.0 * i / 80, y=start.y, yaw=start.yaw))
        feed.tick()
    for _ in range(10):  # stopped: the final pose goes out within one interval, then silence
        ctx.clock.advance(0.05)
        feed.tick()
    times = [float(e["t"]) for e in got]  # type: ignore[arg-type]
    assert all(b - a >= 0.2 - 1e-9 for a, b in itertools.pairwise(times))  # 5 Hz at most
    assert 15 <= len(got) <= 1 + 4 * 5 + 1
    last = got[-1]["pose"]
    assert last == {"x": round(start.x + 2.0, 3), "y": round(start.y, 3), "yaw": round(start.yaw, 3)}
    # samples are not in the event log: a reconnecting client's missed proposals stay in its buffer
    assert not any(e.type == "robot" for e in ctx.events.since(0))


def test_a_pose_that_is_not_finite_is_never_sent(ctx: ToolContext, monkeypatch: pytest.MonkeyPatch) -> None:
    feed = RobotPoseFeed(ctx, max_hz=5.0)
    got = _robot_events(feed)
    real = ctx.robot.state()
    for bad in (Pose2D.model_construct(x=math.nan, y=1.0, yaw=0.0), Pose2D.model_construct(x=1.0, y=math.inf, yaw=0.0)):  # fmt: skip
        # (the robot peers refuse such a pose; a faulty gateway is what this guards against)
        monkeypatch.setattr(ctx.robot, "state", lambda bad=bad: real.model_copy(update={"pose": bad}))
        assert not feed.tick() and got == []
    with pytest.raises(ValueError, match="max_hz"):
        RobotPoseFeed(ctx, max_hz=math.inf)


def _stream(live: Live, headers: dict[str, str], params: dict[str, object], got: list[tuple[str, dict[str, object]]], opened: threading.Event) -> None:  # fmt: skip
    with live.client(headers) as c, c.stream("GET", "/v1/events", params=params) as r:
        opened.set()
        for item in sse_events(r.iter_lines()):  # each as it arrives
            got.append(item)


def test_robot_events_reach_a_viewer_over_http_only_when_asked(live: Live) -> None:
    ctx = live.ctx
    ctx.view()  # the first read of the map places the robot at its start pose
    wait_until(lambda: live.app.state.robot_feed.published >= 1)  # the server's tick sent the start pose
    with_robot: list[tuple[str, dict[str, object]]] = []
    without: list[tuple[str, dict[str, object]]] = []
    o1, o2 = threading.Event(), threading.Event()
    t1 = threading.Thread(target=_stream, args=(live, VIEWER, {"robot": "true", "limit": 1}, with_robot, o1))
    t2 = threading.Thread(target=_stream, args=(live, OPERATOR, {"limit": 1}, without, o2))
    t1.start(), t2.start()
    assert o1.wait(10) and o2.wait(10)
    pose = ctx.robot.pose()
    assert pose is not None
    ctx.robot.set_pose(Pose2D(x=pose.x + 0.5, y=pose.y, yaw=pose.yaw))
    assert isinstance(ctx.clock, SimClock)
    ctx.clock.advance(1.0)  # past the rate bound: the server's tick sends the moved pose
    t1.join(20)
    assert not t1.is_alive()
    kind, body = with_robot[0]
    assert kind == "robot" and body["data"]["pose"]["x"] == round(pose.x + 0.5, 3)  # type: ignore[index]
    assert body["seq"] == 0  # not an event-log entry (and its SSE frame has no id)
    assert body["session_id"] is None  # a global event
    # the operator's plain stream got no robot event; a scene version still comes through it
    from scene_fixture import scene

    ctx.store.publish(scene(3))
    t2.join(20)
    assert [k for k, _ in without] == ["scene_version"]


def test_robot_events_need_a_token(live: Live) -> None:
    r = httpx.get(f"{live.url}/v1/events", params={"robot": "true", "limit": 1}, timeout=10)
    assert r.status_code == 401
    r = httpx.get(f"{live.url}/v1/events", params={"robot": "maybe", "limit": 1}, headers=VIEWER, timeout=10)
    assert r.status_code == 422 and r.json()["field"] == "query.robot"
