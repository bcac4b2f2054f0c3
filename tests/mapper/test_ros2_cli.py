"""The ROS 2 ingest's failure paths through the real CLIs: with nothing publishing, ``cogreal map ros2`` and
``cogreal demo --ros2`` give up after ``--wait-info`` with a typed message and exit 2 (no hang, no
traceback); a bad flag value is refused by name."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    pytest.importorskip("rclpy", reason="ROS 2 wheels absent: pip install -e '.[ros]'")
    dom = str(220 + (os.getpid() + 7) % 13)  # nothing publishes on it
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args, "--ros-domain-id", dom],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )


def test_map_ros2_without_camera_info_exits_2(tmp_path: Path) -> None:
    r = _run("map", "ros2", "--wait-info", "1", "--out", str(tmp_path / "o"), "--no-gaussians")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "no valid CameraInfo on 'camera/color/camera_info' within 1.0 s" in r.stderr
    assert "Traceback" not in r.stderr


def test_map_ros2_refuses_bad_flags(tmp_path: Path) -> None:
    r = _run("map", "ros2", "--slop", "nan", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "slop_s" in r.stderr and "Traceback" not in r.stderr


def test_demo_ros2_without_camera_info_exits_2(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'demo.db'}"
    r = _run("demo", "--ros2", "--wait-info", "1", "--port", "0", "--db", db, "--duration", "30")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "no valid CameraInfo" in r.stderr and "Traceback" not in r.stderr
