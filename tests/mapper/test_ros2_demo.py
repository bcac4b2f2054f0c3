"""``cogreal demo --ros2`` end to end over real DDS: ``python -m mapper.ros2.replay`` (its own process) plays
the ICL micro sequence as a robot's ROS 2 camera + pose; the demo (another process) maps the topics, serves
the tool server on the live store and plays its conversation on that map. The served scene is the one the
mapper published from the ROS 2 frames, and the run ends cleanly at ``--duration``.

Isolation as in test_ros2_live.py: a ROS domain id of its own (10 + pid % 13; the other ROS 2 tests use 30..232) and localhost discovery."""

from __future__ import annotations

import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ICL = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"
FRAMES = 60
pytestmark = [pytest.mark.slow, pytest.mark.data, pytest.mark.timeout(900)]
SAY = ("what objects are in the scene?", "which objects are poorly reconstructed?")


def domain_id() -> int:
    return 10 + os.getpid() % 13


def _env() -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain_id()),
    }


def _lines(stream: object) -> tuple[queue.Queue[str], threading.Thread]:
    """A process's output, line by line, read in a thread (so the test can wait with a deadline)."""
    q: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in stream:  # type: ignore[attr-defined]
            q.put(line)
        q.put("")  # EOF

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    return q, t


def _wait_for(q: queue.Queue[str], pattern: str, seen: list[str], timeout: float) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = q.get(timeout=max(0.1, deadline - time.monotonic()))
        except queue.Empty:
            break
        if line == "":
            break
        seen.append(line)
        m = re.search(pattern, line)
        if m:
            return m
    raise AssertionError(f"no line matching {pattern!r} within {timeout} s:\n{''.join(seen)[-3000:]}")


def _get(url: str, token: str) -> dict[str, object]:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
    with urllib.request.urlopen(req, timeout=30) as r:
        out: dict[str, object] = json.loads(r.read())
        return out


def test_demo_ros2_maps_serves_and_talks_over_dds(tmp_path: Path) -> None:
    if not ICL.is_dir():
        pytest.skip(f"real data {ICL} is absent (see ../shared/data/README.md)")
    pytest.importorskip("rclpy", reason="ROS 2 wheels absent: pip install -e '.[ros]'")
    pytest.importorskip("sensor_msgs.msg", reason="ROS 2 sensor_msgs absent: pip install -e '.[ros]'")
    from scene_model import open_store

    db = tmp_path / "demo.db"
    demo_args = ["demo", "--ros2", "--ros-domain-id", str(domain_id()), "--port", "0"]
    demo_args += ["--db", f"sqlite:///{db}", "--duration", "60", "--ros2-warmup", "5", "--wait-info", "240"]
    demo_args += ["--pose", "camera_pose", "--pose-type", "pose", "--qos", "reliable"]
    demo_args += ["--qos-depth", str(FRAMES + 10), "--match-queue", str(FRAMES + 10), "--pose-wait", "10"]
    demo_args += ["--frame-queue", str(FRAMES + 10)]
    for s in SAY:
        demo_args += ["--say", s]
    demo = subprocess.Popen(
        [sys.executable, "-m", "server.cli", *demo_args],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    replay_args = [str(ICL), "--domain-id", str(domain_id()), "--frames", str(FRAMES), "--rate", "30"]
    replay_args += ["--qos", "reliable", "--qos-depth", str(FRAMES + 10), "--pose-topic", "camera_pose"]
    replay_args += ["--wait-subscribers", "240", "--settle", "6", "--linger", "3"]
    replay = subprocess.Popen(
        [sys.executable, "-m", "mapper.ros2.replay", *replay_args],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    seen: list[str] = []
    assert demo.stdout is not None
    out, pump = _lines(demo.stdout)
    try:
        _wait_for(out, r"cogreal demo: mapping ROS 2 camera/color/image_raw", seen, 300)
        _wait_for(out, r"first Scene Model version published", seen, 300)
        port = int(_wait_for(out, r"tool server: http://127\.0\.0\.1:(\d+)", seen, 120).group(1))
        scene = _get(f"http://127.0.0.1:{port}/v1/scene", "dev-viewer")
        assert int(scene["version"]) >= 1  # type: ignore[call-overload]
        for s in SAY:  # the conversation ran on the live map, each answer naming the version it read
            _wait_for(out, re.escape(f"you> {s}"), seen, 300)
            m = _wait_for(out, r"cr > \[(\w+)[^,]*, v(\d+), ", seen, 60)
            assert m.group(1) != "error" and int(m.group(2)) >= 1, "".join(seen)[-2000:]
        rout, _ = replay.communicate(timeout=300)
        assert replay.returncode == 0, rout
        assert json.loads(rout.strip().splitlines()[-1])["frames"] == FRAMES
        _wait_for(out, r"cogreal demo: done; latest version (\d+)", seen, 300)
        assert demo.wait(timeout=60) == 0, "".join(seen)[-3000:]
    finally:
        for p in (replay, demo):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        pump.join(timeout=10)  # the demo's output reached EOF: its pipe can be closed
        for p in (replay, demo):
            if p.stdout is not None:
                p.stdout.close()
    text = "".join(seen)
    assert "Traceback" not in text, text[-3000:]
    store = open_store(f"sqlite:///{db}")
    try:
        latest = store.latest_version()
        assert latest is not None and latest >= 1
        final = store.latest()
        # the map came from the robot's frames, with the poses of its ROS 2 topic: ICL's room, metres across
        # (objects need the semantic layer's background thread, which a loaded host may not have run yet)
        assert final.mapper.frames >= 10 and final.mapper.pose_source == "external", final.mapper
        assert min(final.bounds.size[:2]) > 0.5, final.bounds
    finally:
        store.close()
