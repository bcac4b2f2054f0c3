from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mapper import (
    ConfigError,
    ExternalPoses,
    GateConfig,
    PoseManager,
    PoseSourceKind,
    SupervisionGate,
    TrackerConfig,
    ate_rmse,
    interpolate_poses,
    psnr,
    ssim,
    ssim_reference,
    umeyama_rigid,
)
from mapper._tracking import KLTTracker
from mapper.datasets import Frame, Intrinsics, OrbitTrajectory, PoseSample, RedwoodDataset, SyntheticDataset


def _quat_slerp_reference(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    th = math.acos(min(1.0, d))
    if th < 1e-9:
        return q0
    return (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)


def test_interpolation_is_slerp_plus_linear() -> None:
    R0, R1 = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]), Rotation.from_euler("xyz", [0.5, -0.4, 1.2])
    T0, T1 = np.eye(4), np.eye(4)
    T0[:3, :3], T1[:3, :3] = R0.as_matrix(), R1.as_matrix()
    T0[:3, 3], T1[:3, 3] = [0, 0, 0], [1, 2, 3]
    out = interpolate_poses(np.array([10.0, 12.0]), np.stack([T0, T1]), np.array([10.5]))[0]
    q = _quat_slerp_reference(R0.as_quat(), R1.as_quat(), 0.25)
    np.testing.assert_allclose(
        Rotation.from_matrix(out[:3, :3]).as_quat() * np.sign(q[3]), q * np.sign(q[3]), atol=1e-9
    )
    np.testing.assert_allclose(out[:3, 3], [0.25, 0.5, 0.75])


def test_external_time_offset_and_gaps() -> None:
    samples = [PoseSample(timestamp=t, T=np.eye(4)) for t in (0.0, 0.1, 0.2, 1.5)]
    for s, x in zip(samples, (0.0, 1.0, 2.0, 3.0), strict=True):
        s.T[0, 3] = x
    ext = ExternalPoses(samples, time_offset=0.05, max_gap=0.5)
    T = ext.pose_at(0.0)
    assert T is not None and T[0, 3] == pytest.approx(0.5)
    assert ext.pose_at(0.5) is None  # inside the 0.2 .. 1.5 gap
    assert ext.pose_at(-1.0) is None
    with pytest.raises(Exception, match="not after"):
        ext.push(PoseSample(timestamp=1.0, T=np.eye(4)))


@pytest.fixture(scope="module")
def orbit() -> SyntheticDataset:
    K = Intrinsics(width=320, height=240, fx=260, fy=260, cx=159.5, cy=119.5)
    return SyntheticDataset(intrinsics=K, trajectory=OrbitTrajectory(frames=14, revolutions=14 / 300))


@pytest.mark.parametrize("method", ["klt", "orb"])
def test_tracker_follows_synthetic_orbit(orbit: SyntheticDataset, method: str) -> None:
    pm = PoseManager(
        orbit.intrinsics,
        PoseSourceKind.TRACKER,
        None,
        TrackerConfig(method=method, min_inliers=20, image_scale=1.0),  # type: ignore[arg-type]
    )
    est, ref = [], []
    for f in orbit:
        p = pm.estimate(f)
        assert p is not None and f.T_world_cam is not None
        est.append(p.T_world_cam)
        ref.append(f.T_world_cam)
    assert pm.counts["tracker"] == len(orbit)
    assert ate_rmse(np.stack(est), np.stack(ref), align=False) < 0.04


def test_klt_tracks_without_redetecting_and_relocalises_with_orb(orbit: SyntheticDataset) -> None:
    """KLT detects corners at keyframes only; with too few corners to follow it relocalises every frame
    through ORB against its keyframes, and still follows the orbit."""
    frames = list(orbit)
    tr = KLTTracker(orbit.intrinsics, TrackerConfig(min_inliers=20, image_scale=1.0))
    assert frames[0].T_world_cam is not None
    tr.observe(frames[0].color, frames[0].depth, frames[0].T_world_cam, 0)
    refs = [r for r in (tr.track(f.color, f.depth, f.index) for f in frames[1:]) if r.ok]
    assert len(refs) == len(frames) - 1 and tr.relocalised == 0
    assert tr.keyframe_count < len(frames) // 2  # followed, not re-detected every frame
    starved = KLTTracker(orbit.intrinsics, TrackerConfig(min_inliers=20, image_scale=1.0, klt_features=10))
    starved.observe(frames[0].color, frames[0].depth, frames[0].T_world_cam, 0)
    est = []
    for f in frames[1:]:
        r = starved.track(f.color, f.depth, f.index)
        assert r.ok and r.T_world_cam is not None and r.reference.startswith("relocalised")
        assert f.T_world_cam is not None
        est.append(np.linalg.norm(r.T_world_cam[:3, 3] - f.T_world_cam[:3, 3]))
    # frame-to-frame ORB (each relocalised frame becomes a keyframe) drifts more than KLT
    assert starved.relocalised == len(frames) - 1 and max(est) < 0.15
    # a frame with nothing to match is reported lost, and the next real frame is tracked again
    blank = np.zeros_like(frames[1].color)
    assert not tr.track(blank, frames[1].depth, 99).ok
    assert tr.track(frames[-1].color, frames[-1].depth, 100).ok


def test_switching_keeps_the_map_continuous(orbit: SyntheticDataset) -> None:
    """External poses with an outage (frames 5-9): the tracker bridges it from the last external pose,
    and when the external source returns the pose does not jump."""
    ref = orbit.reference_trajectory()
    assert ref is not None
    offset = np.eye(4)
    offset[:3, 3] = [0.0, 0.0, 0.0]
    samples = [s for i, s in enumerate(ref) if not 5 <= i <= 9]
    ext = ExternalPoses(samples, max_gap=0.05)
    pm = PoseManager(
        orbit.intrinsics, PoseSourceKind.AUTO, ext, TrackerConfig(min_inliers=20, image_scale=1.0)
    )
    out = []
    for f in orbit:
        p = pm.estimate(f)
        assert p is not None
        out.append(p)
    assert [p.source for p in out] == ["external"] * 5 + ["tracker"] * 5 + ["external"] * 4
    pos = np.stack([p.T_world_cam[:3, 3] for p in out])
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    true_steps = np.linalg.norm(np.diff(np.stack([s.T[:3, 3] for s in ref]), axis=0), axis=1)
    assert np.all(np.abs(steps - true_steps) < 0.04)
    # run-time switch to tracker-only and back
    pm.set_mode(PoseSourceKind.TRACKER)
    assert pm.mode is PoseSourceKind.TRACKER
    with pytest.raises(ConfigError):
        PoseManager(orbit.intrinsics, PoseSourceKind.EXTERNAL, None)


def test_gate_rejects_blur_and_fast_rotation(orbit: SyntheticDataset) -> None:
    gate = SupervisionGate(GateConfig(method="sharpness"))
    f = orbit[0]
    for _ in range(3):
        assert gate.accept(f)
    blurred = Frame(
        index=1,
        timestamp=0.1,
        color=cv2.GaussianBlur(f.color, (15, 15), 5),
        depth=f.depth,
        intrinsics=f.intrinsics,
    )
    assert not gate.accept(blurred)
    g2 = SupervisionGate()
    fast = Frame(
        index=2,
        timestamp=0.2,
        color=f.color,
        depth=f.depth,
        intrinsics=f.intrinsics,
        gyro=np.array([0, 0, 3.0]),
    )
    slow = Frame(
        index=3,
        timestamp=0.3,
        color=f.color,
        depth=f.depth,
        intrinsics=f.intrinsics,
        gyro=np.array([0, 0, 0.2]),
    )
    assert not g2.accept(fast) and g2.accept(slow) and g2.rejected == 1


def test_metrics_against_references() -> None:
    rng = np.random.default_rng(0)
    a = rng.random((16, 18, 3))
    b = np.clip(a + rng.normal(0, 0.05, a.shape), 0, 1)
    assert ssim(a, b) == pytest.approx(ssim_reference(a, b), abs=1e-9)
    assert ssim(a, a) == pytest.approx(1.0)
    assert psnr(a, a + 0.1) == pytest.approx(20.0)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 0.7).as_matrix()
    T[:3, 3] = [1, -2, 0.5]
    P = rng.normal(size=(20, 3))
    np.testing.assert_allclose(umeyama_rigid(P, P @ T[:3, :3].T + T[:3, 3]), T, atol=1e-9)
    poses = np.repeat(np.eye(4)[None], 20, 0)
    poses[:, :3, 3] = P
    moved = np.einsum("ij,njk->nik", T, poses)
    assert ate_rmse(poses, moved) < 1e-9 and ate_rmse(poses, moved, align=False) > 1.0


def test_klt_tracker_on_real_icl_frames(icl_root: Path) -> None:
    """The default (KLT) tracker on the first 60 real frames (640x480) against the reference trajectory."""
    ds = RedwoodDataset(icl_root)
    frames = [ds[i] for i in range(60)]
    pm = PoseManager(ds.intrinsics, PoseSourceKind.TRACKER, None, TrackerConfig())
    est = []
    for f in frames:
        p = pm.estimate(f)
        assert p is not None
        est.append(p.T_world_cam)
    ref = np.stack([f.T_world_cam for f in frames if f.T_world_cam is not None])
    assert pm.counts["tracker"] == 60 and isinstance(pm.tracker, KLTTracker)
    assert pm.tracker.keyframe_count < 20 and pm.tracker.relocalised == 0
    assert ate_rmse(np.stack(est), ref) < 0.015  # measured 0.49 cm (ORB: 1.60 cm)
