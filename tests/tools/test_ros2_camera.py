"""The ROS 2 robot peer publishes the RGB-D its camera would see at its current pose (rendered from
the scene layout), over real DDS: the frame received equals the renderer's view at the received
camera pose, and that pose is the robot's amcl pose plus the camera mount."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="rclpy (the ros extra: ros-kilted-rclpy wheels) is not installed")

import sys  # noqa: E402

from scene_model import SceneLayout, SceneModel  # noqa: E402
from tools.robots._camera import RobotCamera  # noqa: E402
from tools.robots.ros2 import matrix_from_pose, quaternion_from_matrix, yaw_from_quaternion  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))

from robot_peers import ROOT, domain_id, spawn  # noqa: E402

SCENE = ROOT / "eval_corpus" / "scenes" / "living_room"


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        T = np.array(matrix_from_pose(1.0, 2.0, 3.0, *q))
        back = np.array(matrix_from_pose(1.0, 2.0, 3.0, *quaternion_from_matrix(T)))
        assert np.allclose(T, back, atol=1e-9)
    with pytest.raises(ValueError):
        matrix_from_pose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_peer_publishes_the_view_at_its_pose(tmp_path: Path) -> None:
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from rclpy.context import Context
    from sensor_msgs.msg import CameraInfo, Image

    last = SceneModel.model_validate_json((SCENE / "versions.jsonl").read_text().splitlines()[-1])
    scene = tmp_path / "scene.json"
    scene.write_text(last.model_dump_json())
    dom = domain_id()
    proc = spawn(
        "tools.robots.ros2_peer",
        "--scene", str(scene), "--layout", str(SCENE / "layout.json"), "--domain-id", str(dom),
        "--camera-hz", "4",
    )  # fmt: skip
    got: dict[str, Any] = {}  # the first amcl pose, then the four camera messages of one stamp
    by_stamp: dict[tuple[int, int], dict[str, Any]] = {}
    lock = threading.Lock()

    def put(topic: str, m: Any) -> None:
        # the four topics are separate DDS streams: their first messages need not be of one frame
        with lock:
            if topic == "amcl":
                got.setdefault("amcl", m)
                return
            d = by_stamp.setdefault((m.header.stamp.sec, m.header.stamp.nanosec), {})
            d[topic] = m
            if len(d) == 4 and "camera/pose" not in got:
                got.update(d)

    c = Context()
    rclpy.init(context=c, domain_id=dom)
    n = rclpy.create_node("camera_check", context=c)
    for typ, topic in (
        (Image, "camera/color/image_raw"),
        (Image, "camera/depth/image_raw"),
        (CameraInfo, "camera/color/camera_info"),
        (PoseStamped, "camera/pose"),
    ):
        n.create_subscription(typ, topic, lambda m, t=topic: put(t, m), 5)
    n.create_subscription(PoseWithCovarianceStamped, "amcl_pose", lambda m: put("amcl", m), 5)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=c)
    ex.add_node(n)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    th.start()
    try:
        end = time.monotonic() + 120
        while len(got) < 5 and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.1)
        assert len(got) == 5, f"received only {sorted(got)}"
    finally:
        stop.set()
        th.join(5)
        n.destroy_node()
        rclpy.shutdown(context=c)
        proc.kill()
        proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()
    col, dep, info, cam = (
        got["camera/color/image_raw"],
        got["camera/depth/image_raw"],
        got["camera/color/camera_info"],
        got["camera/pose"],
    )
    assert (col.encoding, dep.encoding) == ("rgb8", "32FC1")
    assert col.header.stamp == dep.header.stamp == info.header.stamp == cam.header.stamp
    h, w = col.height, col.width
    color = np.frombuffer(bytes(col.data), np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(bytes(dep.data), np.float32).reshape(h, w)
    p, q = cam.pose.position, cam.pose.orientation
    T = np.array(matrix_from_pose(p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    cam_local = RobotCamera(SceneLayout.model_validate_json((SCENE / "layout.json").read_text()))
    assert list(info.k) == pytest.approx(
        [cam_local.K.fx, 0, cam_local.K.cx, 0, cam_local.K.fy, cam_local.K.cy, 0, 0, 1]
    )
    ref_color, ref_depth, _ = cam_local.render_at(T)
    assert np.abs(ref_depth - depth).max() < 1e-3 and (depth > 0).mean() > 0.9
    assert np.mean(np.abs(ref_color.astype(int) - color.astype(int))) < 0.5
    # the camera rides on the robot: its pose is the robot's (idle at its start) plus the mount
    a = got["amcl"].pose.pose
    yaw = yaw_from_quaternion(a.orientation.x, a.orientation.y, a.orientation.z, a.orientation.w)
    assert np.allclose(T, cam_local.pose(a.position.x, a.position.y, yaw), atol=1e-6)
    assert math.hypot(a.position.x - last.robot.position[0], a.position.y - last.robot.position[1]) < 1e-6  # type: ignore[union-attr]
