"""Gravity alignment (mapper.datasets.gravity_align): a y-down copy of a synthetic sequence comes back
z up with its floor at 0; the IMU and camera fallbacks; the live loop aligns real data by default; and
on the real ICL living room the floor ends up the plane z = 0 of the published Scene Model."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mapper.datasets import (
    AlignedDataset,
    Frame,
    GravityAlignConfig,
    Intrinsics,
    OrbitTrajectory,
    PoseSample,
    SyntheticDataset,
    estimate_gravity_alignment,
    gravity_align,
    open_dataset,
)
from mapper.datasets._align import (
    _ransac_up,
    _ransac_up_reference,
    angle_deg,
    backproject,
    rotation_between,
)

K160 = Intrinsics(width=160, height=120, fx=130.0, fy=130.0, cx=79.5, cy=59.5)
Z = np.array([0.0, 0.0, 1.0])


def _rot(axis: Sequence[float], deg: float) -> np.ndarray:
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    x = math.radians(deg)
    ax = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R: np.ndarray = np.eye(3) + math.sin(x) * ax + (1 - math.cos(x)) * ax @ ax
    return R


def _ydown(tilt_deg: float = 6.0) -> np.ndarray:
    """A dataset-from-world transform: z up -> y down (camera style), a tilt, an offset."""
    Q = np.eye(4)
    Q[:3, :3] = _rot((0.3, 0.2, 1.0), tilt_deg) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], np.float64)
    Q[:3, 3] = (0.4, -1.3, 2.2)
    return Q


@pytest.fixture(scope="module")
def synth() -> SyntheticDataset:
    return SyntheticDataset(intrinsics=K160, trajectory=OrbitTrajectory(frames=24, revolutions=0.25))


class _WithAccel:
    """A dataset whose frames carry an accelerometer reading (``up`` in the world, seen from each camera),
    with a small bias so it is not the floor's normal exactly."""

    def __init__(self, inner: Any, up_world: np.ndarray, bias: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.inner, self.up, self.bias = inner, up_world, np.asarray(bias, np.float64)
        self.name, self.intrinsics = "accel", inner.intrinsics

    def __len__(self) -> int:
        return len(self.inner)

    def __getitem__(self, i: int) -> Frame:
        f: Frame = self.inner[i]
        assert f.T_world_cam is not None
        a = f.T_world_cam[:3, :3].T @ (9.81 * self.up) + self.bias
        return f.model_copy(update={"accel": a})

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        r: Sequence[PoseSample] | None = self.inner.reference_trajectory()
        return r


def _up_error_deg(T_world_dataset: np.ndarray, Q: np.ndarray) -> float:
    """Angle between the recovered map's +z and the true one (map <- dataset <- true world)."""
    M = T_world_dataset @ Q
    return angle_deg(M[:3, :3] @ Z, Z)


def test_rotation_between_maps_and_is_proper() -> None:
    rng = np.random.default_rng(3)
    for a in [*rng.normal(size=(20, 3)), np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])]:
        R = rotation_between(a, Z)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(R @ (a / np.linalg.norm(a)), Z, atol=1e-9)


def test_ydown_synthetic_is_recovered_z_up_with_floor_at_zero(synth: SyntheticDataset) -> None:
    Q = _ydown()
    ydown = AlignedDataset(synth, Q)  # the synthetic living room as a camera-style (y down) recording
    assert not hasattr(ydown, "layout")
    a = estimate_gravity_alignment(ydown, GravityAlignConfig(pixel_step=4))
    assert a.method == "floor"
    err = _up_error_deg(a.T_world_dataset, Q)
    assert err < 2.0, err
    M = a.T_world_dataset @ Q
    floor_pt = M @ np.array([1.0, 0.5, synth.layout.floor_z, 1.0])
    assert abs(floor_pt[2]) < 0.02
    # the recovered map is a rigid copy of the truth: camera heights above the floor are kept
    aligned = AlignedDataset(ydown, a)
    for i in (0, 11, 23):
        T_true, T_new = synth[i].T_world_cam, aligned[i].T_world_cam
        assert T_true is not None and T_new is not None
        assert T_new[2, 3] == pytest.approx(T_true[2, 3] - synth.layout.floor_z, abs=0.03)
    assert aligned[0].T_world_cam is not None
    assert np.allclose(aligned[0].T_world_cam[:2, 3], 0.0, atol=1e-9)  # camera 0 above the origin
    ref = aligned.reference_trajectory()
    assert ref is not None and np.allclose(ref[5].T, aligned[5].T_world_cam)  # type: ignore[arg-type]


def test_camera_fallback_without_a_floor(synth: SyntheticDataset) -> None:
    Q = _ydown()
    ydown = AlignedDataset(synth, Q)
    a = estimate_gravity_alignment(ydown, GravityAlignConfig(pixel_step=4, max_tilt_deg=0.01))
    assert a.method == "camera"  # no plane within 0.01 deg of the cameras' up: none is the floor
    cams = [ydown[int(i)].T_world_cam for i in np.rint(np.linspace(0, 23, 8))]  # the 8 samples
    mean_up = -np.mean([T[:3, 1] for T in cams if T is not None], axis=0)
    R = a.T_world_dataset[:3, :3]
    assert angle_deg(R @ mean_up, Z) < 1e-6
    # the orbit's cameras look down at the room: the fallback is off by about that pitch, not more
    assert _up_error_deg(a.T_world_dataset, Q) < 30.0


def test_imu_gravity_beats_the_floor_when_present(synth: SyntheticDataset) -> None:
    Q = _ydown()
    up_dataset = Q[:3, :3] @ Z
    ds = _WithAccel(AlignedDataset(synth, Q), up_dataset, bias=(0.02, -0.01, 0.03))
    a = estimate_gravity_alignment(ds, GravityAlignConfig(pixel_step=4))
    assert a.method == "imu"
    assert _up_error_deg(a.T_world_dataset, Q) < 0.5
    M = a.T_world_dataset @ Q
    assert abs((M @ np.array([1.0, 0.5, synth.layout.floor_z, 1.0]))[2]) < 0.03
    assert estimate_gravity_alignment(ds, GravityAlignConfig(pixel_step=4, source="floor")).method == "floor"


def test_vectorised_ransac_matches_the_reference(synth: SyntheticDataset) -> None:
    f = synth[0]
    assert f.T_world_cam is not None
    pts = backproject(f, f.T_world_cam, 6, 6.0)
    cfg = GravityAlignConfig(ransac_iterations=60)
    prior = _rot((1.0, 0.0, 0.0), 10.0) @ Z
    n_fast, c_fast = _ransac_up(pts, prior, cfg)
    n_ref, c_ref = _ransac_up_reference(pts, prior, cfg)
    assert c_fast == c_ref > 0
    assert np.allclose(n_fast, n_ref, atol=1e-9)


def test_gravity_align_modes(synth: SyntheticDataset) -> None:
    assert gravity_align(synth) is synth  # synthetic data is already z up
    assert gravity_align(synth, GravityAlignConfig(mode="off")) is synth
    forced = gravity_align(synth, GravityAlignConfig(mode="on", pixel_step=4))
    assert isinstance(forced, AlignedDataset) and forced.alignment.method == "floor"
    ydown = AlignedDataset(synth, _ydown())
    assert gravity_align(ydown) is ydown  # already aligned once: not again
    assert ydown.alignment.method == "fixed"
    assert ydown.fps == synth.fps and ydown.intrinsics == synth.intrinsics


def test_no_poses_gives_identity() -> None:
    class NoPoses:
        name, intrinsics = "np", K160

        def __len__(self) -> int:
            return 2

        def __getitem__(self, i: int) -> Frame:
            return Frame(
                index=i,
                timestamp=i / 30,
                color=np.zeros((120, 160, 3), np.uint8),
                depth=np.ones((120, 160), np.float32),
                intrinsics=K160,
            )

        def reference_trajectory(self) -> None:
            return None

    a = estimate_gravity_alignment(NoPoses())
    assert a.method == "none" and np.array_equal(a.T_world_dataset, np.eye(4))


def test_live_mapping_aligns_real_data_by_default(synth: SyntheticDataset, tmp_path: Path) -> None:
    from mapper.semantics import LiveConfig, PublishConfig, run_live_mapping
    from scene_model import open_store

    ydown = _Plain(AlignedDataset(synth, _ydown()))  # a y-down dataset that is not marked aligned
    base = {
        "gaussians": False,
        "pace": None,
        "segmenter": "none",
        "publish": PublishConfig(interval_s=100.0, clock="dataset"),
        "max_frames": 12,
    }
    floors = {}
    for mode in ("auto", "off"):
        url = f"sqlite:///{tmp_path}/{mode}.db"
        cfg = LiveConfig(gravity_align=GravityAlignConfig(mode=mode, pixel_step=4), **base)  # type: ignore[arg-type]
        res = run_live_mapping(ydown, url, config=cfg)
        assert res.alignment == ("floor" if mode == "auto" else "none")
        store = open_store(url)
        try:
            floors[mode] = store.latest().bounds.floor_z
        finally:
            store.close()
    assert abs(floors["auto"]) < 0.05
    assert abs(floors["off"]) > 0.3  # in the y-down frame the "floor" percentile is somewhere else


class _Plain:
    """Forwards a dataset's frames, hiding that it is an ``AlignedDataset``."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name, self.intrinsics, self.fps = inner, "plain", inner.intrinsics, 30.0

    def __len__(self) -> int:
        return len(self.inner)

    def __getitem__(self, i: int) -> Frame:
        f: Frame = self.inner[i]
        return f

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        r: Sequence[PoseSample] | None = self.inner.reference_trajectory()
        return r


# ---- the real ICL-NUIM living room -------------------------------------------------------------------
ICL_ALIGN_UP = (-0.00134, -0.99957, -0.02930)  # bench/record_scenes.py ICL_ALIGN's third row (hand fit)


def test_icl_floor_is_z_after_alignment(icl_root: Path) -> None:
    ds = open_dataset(str(icl_root))
    a = estimate_gravity_alignment(ds)
    assert a.method == "floor" and a.floor_inliers > 2000
    assert angle_deg(a.up_dataset, ICL_ALIGN_UP) < 2.0  # the hand fit on every 15th frame agrees
    assert a.camera_tilt_deg > 5.0  # the cameras look down: camera "up" alone would be wrong
    aligned = gravity_align(ds)
    assert isinstance(aligned, AlignedDataset)
    again = estimate_gravity_alignment(aligned, GravityAlignConfig(origin="dataset"))
    assert again.method == "floor"
    assert angle_deg(again.up_dataset, Z) < 0.5
    assert abs(again.floor_height) < 0.01


def test_icl_published_floor_is_zero(icl_root: Path, tmp_path: Path) -> None:
    from mapper.semantics import LiveConfig, PublishConfig, run_live_mapping
    from scene_model import open_store

    url = f"sqlite:///{tmp_path}/icl.db"
    cfg = LiveConfig(
        gaussians=False,
        pace=None,
        segmenter="none",
        publish=PublishConfig(interval_s=100.0, clock="dataset"),
        max_frames=15,
    )
    res = run_live_mapping(str(icl_root), url, config=cfg)
    assert res.alignment == "floor"
    store = open_store(url)
    try:
        snap = store.latest()
    finally:
        store.close()
    assert abs(snap.bounds.floor_z) < 0.05
    assert snap.robot is not None and snap.robot.position[2] > 0.2  # the camera is above the floor
    assert snap.bounds.aabb.max[2] > 1.0  # the room goes up along +z
