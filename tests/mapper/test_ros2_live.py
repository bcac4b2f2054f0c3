"""Live RGB-D over real DDS: ``python -m mapper.ros2.replay`` (its own process) plays the ICL micro sequence as
ROS 2 Image / CameraInfo / PoseStamped messages at 30 Hz; ``cogreal map ros2`` (another process) maps them
and publishes Scene Model versions. An offline run of the very frames the live mapper received (same
config) must give the same Scene Model: object count, bounds and mesh bounds within 2 cm.

Isolation: a ROS domain id of its own (220 + pid % 13; tools' robot tests use 30..219) and localhost-only
discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
ICL = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"
FRAMES = 90  # 3 s of the sequence at 30 Hz
pytestmark = [pytest.mark.slow, pytest.mark.data, pytest.mark.timeout(900)]

FLAGS = dict(
    pose="camera_pose",
    pose_type="pose",
    qos="reliable",
    # generous queues and pose wait: on a loaded 2-core machine the GIL delays callbacks by seconds; the
    # test is about the data path being exact, the drop policy is tested in test_ros2_ingest_units.py
    qos_depth=FRAMES + 10,
    match_queue=FRAMES + 10,
    pose_wait=10.0,
    frame_queue=FRAMES + 10,
    idle_timeout=8.0,
    semantic_rate=2.2,  # a period that is no multiple of 1/30 s: nanosecond stamps cannot flip a due frame
)


def domain_id() -> int:
    return 220 + os.getpid() % 13


def _env() -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain_id()),
    }


def _cli_args(out: Path) -> list[str]:
    a = ["map", "ros2", "--ros-domain-id", str(domain_id()), "--out", str(out), "--no-gaussians"]
    a += ["--semantic-sync", "--wait-info", "120"]
    for k, v in FLAGS.items():
        a += [f"--{k.replace('_', '-')}", str(v)]
    return a


class _Replayed:
    """The frames the live mapper received, offline: aligned ICL frames re-indexed and re-stamped as
    the live ones were, their poses as the reference trajectory (the offline external pose source)."""

    name = "icl_offline"

    def __init__(self, ds: Any, picks: list[tuple[int, float]]) -> None:
        self._frames = [
            ds[k].model_copy(update={"index": j, "timestamp": t}) for j, (k, t) in enumerate(picks)
        ]
        self.intrinsics = ds.intrinsics
        self.fps = 30.0

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> Any:
        return self._frames[i]

    def reference_trajectory(self) -> Any:
        from mapper.datasets import PoseSample

        return [PoseSample(timestamp=f.timestamp, T=f.T_world_cam) for f in self._frames]


def _mesh_bounds(path: Path) -> np.ndarray:
    import open3d as o3d

    v = np.asarray(o3d.io.read_triangle_mesh(str(path)).vertices)
    return np.stack([v.min(axis=0), v.max(axis=0)])


def test_live_ros2_matches_offline(tmp_path: Path) -> None:
    if not ICL.is_dir():
        pytest.skip(f"real data {ICL} is absent (see ../shared/data/README.md)")
    pytest.importorskip("rclpy", reason="ROS 2 wheels absent: pip install -e '.[ros]'")
    pytest.importorskip("sensor_msgs.msg", reason="ROS 2 sensor_msgs absent: pip install -e '.[ros]'")
    from mapper.datasets import GravityAlignConfig, gravity_align, open_dataset
    from mapper.ros2._cli import ingest_config, live_config
    from mapper.semantics import run_live_mapping
    from scene_model import open_store
    from server.cli import build_parser

    live_out = tmp_path / "live"
    mapper = subprocess.Popen(
        [sys.executable, "-m", "server.cli", *_cli_args(live_out)],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    replay: subprocess.Popen[str] | None = None
    try:
        assert mapper.stderr is not None
        deadline = time.monotonic() + 120
        line = ""
        while "cogreal map ros2:" not in line:  # subscribed (its heavy imports are done)
            assert time.monotonic() < deadline and mapper.poll() is None, "the mapper did not start"
            line = mapper.stderr.readline()
        log = tmp_path / "published.jsonl"
        replay = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mapper.ros2.replay",
                str(ICL),
                "--domain-id",
                str(domain_id()),
                "--frames",
                str(FRAMES),
                "--rate",
                "30",
                "--qos",
                "reliable",
                "--qos-depth",
                str(FRAMES + 10),
                "--pose-topic",
                "camera_pose",
                "--settle",
                "6",  # a loaded host needs seconds before the readers match the writers
                "--log",
                str(log),
            ],
            cwd=ROOT,
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        rout, _ = replay.communicate(timeout=240)
        assert replay.returncode == 0, rout
        summary = json.loads(rout.strip().splitlines()[-1])
        assert summary["frames"] == FRAMES
        _mout, merr = mapper.communicate(timeout=400)
        assert mapper.returncode == 0, merr[-3000:]
    finally:
        for p in (replay, mapper):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)

    metrics = json.loads((live_out / "metrics.json").read_text())
    ingest = metrics["ingest"]
    # nothing refused but images that beat the first CameraInfo through discovery; no callback failed
    assert set(ingest["bad"]) <= {"no_info"} and ingest["callback_errors"] == 0 and ingest["error"] is None
    assert ingest["pairs"] >= ingest["frames_out"] > 0
    by_stamp = {
        r["stamp_ns"]: r["index"] for r in map(json.loads, log.read_text().splitlines())
    }  # published frame -> dataset index
    delivered = [ln.split(",") for ln in (live_out / "frames.csv").read_text().splitlines()[1:]]
    assert [by_stamp[int(ns)] for _, _, ns, _ in delivered] == sorted(
        by_stamp[int(ns)] for _, _, ns, _ in delivered
    )
    # the frames it fused (a frame whose pose came later than pose_wait_s is skipped, counted 'lost')
    fused = [float(ln.split()[0]) for ln in (live_out / "trajectory.txt").read_text().splitlines()]
    stamp_of_t = {round(float(t), 6): int(ns) for _, t, ns, _ in delivered}
    picks = [(by_stamp[stamp_of_t[round(t, 6)]], t) for t in fused]
    assert len(picks) >= 20, f"only {len(picks)} of {FRAMES} frames were fused: {metrics}"
    assert metrics["frames_fused"] == len(picks) == metrics["pose_counts"]["external"]

    # the same frames offline, through the same live loop and config
    args = build_parser(_cli_args(live_out)).parse_args(_cli_args(live_out))
    cfg = live_config(args, ingest_config(args)).model_copy(
        update={"gravity_align": GravityAlignConfig(mode="off")}  # _Replayed is aligned already
    )
    ds = gravity_align(open_dataset(str(ICL)), GravityAlignConfig())
    offline_mesh = tmp_path / "offline_mesh.ply"
    res = run_live_mapping(
        _Replayed(ds, picks),
        f"sqlite:///{tmp_path / 'offline.db'}",
        config=cfg,
        on_done=lambda m: m.save_mesh(offline_mesh),
    )
    assert res.frames == len(picks)

    live_store, off_store = (
        open_store(f"sqlite:///{live_out / 'scene.db'}"),
        open_store(f"sqlite:///{tmp_path / 'offline.db'}"),
    )
    try:
        live, off = live_store.latest(), off_store.latest()
    finally:
        live_store.close()
        off_store.close()
    assert live.mapper.frames == off.mapper.frames == len(picks)
    assert len(live.active_objects) == len(off.active_objects) == metrics["objects"] == res.objects
    assert np.allclose(live.bounds.aabb.min, off.bounds.aabb.min, atol=0.02)
    assert np.allclose(live.bounds.aabb.max, off.bounds.aabb.max, atol=0.02)
    assert np.allclose(_mesh_bounds(live_out / "mesh.ply"), _mesh_bounds(offline_mesh), atol=0.02)
    if live.robot is not None and off.robot is not None:
        assert np.allclose(live.robot.position, off.robot.position, atol=0.02)
