from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mapper import DatasetError, DepthNoise
from mapper._geometry import tq_from_pose
from mapper.datasets import (
    Frame,
    Intrinsics,
    RedwoodDataset,
    ReplicaDataset,
    SyntheticDataset,
    TUMDataset,
    associate,
    read_log,
    write_log,
)
from mapper.datasets._io import write_color, write_depth


def test_icl_loads_with_trajectory(icl_root: Path) -> None:
    ds = RedwoodDataset(icl_root)
    assert len(ds) == 211
    f = ds[5]
    assert f.color.shape == (480, 640, 3) and f.color.dtype == np.uint8
    assert f.depth.dtype == np.float32
    valid = f.depth[f.depth > 0]
    assert 0.8 < valid.min() and valid.max() < 3.0
    assert f.T_world_cam is not None
    ref = ds.reference_trajectory()
    assert ref is not None and len(ref) == 211
    np.testing.assert_allclose(ref[0].T, np.eye(4), atol=1e-6)


def test_redwood5_uses_rgbd_match(redwood5_root: Path) -> None:
    ds = RedwoodDataset(redwood5_root)
    assert len(ds) == 5
    assert ds[4].color.shape[:2] == ds[4].depth.shape


def test_log_roundtrip(tmp_path: Path) -> None:
    poses = [np.eye(4), np.diag([1.0, -1.0, -1.0, 1.0])]
    poses[1][:3, 3] = [1, 2, 3]
    write_log(tmp_path / "t.log", poses)
    back = read_log(tmp_path / "t.log")
    np.testing.assert_allclose(np.stack(back), np.stack(poses))
    (tmp_path / "bad.log").write_text("0 0 1\n1 0 0\n")
    with pytest.raises(DatasetError, match="multiple of 5"):
        read_log(tmp_path / "bad.log")


def test_frame_validation_names_the_field(tiny_synthetic: SyntheticDataset) -> None:
    f = tiny_synthetic[0]
    with pytest.raises(ValueError, match="depth"):
        Frame(index=0, timestamp=0, color=f.color, depth=f.depth.astype(np.float64), intrinsics=f.intrinsics)
    with pytest.raises(ValueError, match="intrinsics"):
        Frame(index=0, timestamp=0, color=f.color, depth=f.depth, intrinsics=f.intrinsics.scaled(40, 30))


def test_associate_is_one_to_one() -> None:
    pairs = associate([0.0, 0.033, 0.066], [0.001, 0.035, 0.2], max_dt=0.01)
    assert pairs == [(0, 0), (1, 1)]


def _write_frames(ds: SyntheticDataset, n: int) -> list[Frame]:
    return [ds[i] for i in range(n)]


def test_tum_layout_roundtrip(tmp_path: Path, tiny_synthetic: SyntheticDataset) -> None:
    frames = _write_frames(tiny_synthetic, 6)
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    rgb, dep, gt = ["# rgb"], ["# depth"], ["# ground truth"]
    t0 = 1305031102.0
    for f in frames:
        t = t0 + f.timestamp
        write_color(tmp_path / "rgb" / f"{t:.6f}.png", f.color)
        write_depth(tmp_path / "depth" / f"{t + 0.004:.6f}.png", f.depth, 5000.0)
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        dep.append(f"{t + 0.004:.6f} depth/{t + 0.004:.6f}.png")
    # ground truth at its own (denser, offset) clock: interpolation must recover the frame poses
    ref = tiny_synthetic.reference_trajectory()
    assert ref is not None
    for s in ref:
        tt, q = tq_from_pose(s.T)
        gt.append(f"{t0 + s.timestamp:.6f} " + " ".join(f"{v:.9f}" for v in [*tt, *q]))
    for name, lines in (("rgb.txt", rgb), ("depth.txt", dep), ("groundtruth.txt", gt)):
        (tmp_path / name).write_text("\n".join(lines) + "\n")
    ds = TUMDataset(tmp_path, intrinsics=frames[0].intrinsics)
    assert len(ds) == 6
    for f, g in zip(frames, ds, strict=True):
        np.testing.assert_array_equal(g.color, f.color)
        np.testing.assert_allclose(g.depth, f.depth, atol=1.0 / 5000 + 1e-6)
        assert g.T_world_cam is not None and f.T_world_cam is not None
        np.testing.assert_allclose(g.T_world_cam, f.T_world_cam, atol=1e-5)


def test_replica_layout_roundtrip(tmp_path: Path, tiny_synthetic: SyntheticDataset) -> None:
    frames = _write_frames(tiny_synthetic, 4)
    (tmp_path / "results").mkdir()
    rows = []
    for f in frames:
        write_color(tmp_path / "results" / f"frame{f.index:06d}.png", f.color)
        write_depth(tmp_path / "results" / f"depth{f.index:06d}.png", f.depth, 6553.5)
        assert f.T_world_cam is not None
        rows.append(" ".join(f"{v:.9e}" for v in f.T_world_cam.reshape(-1)))
    (tmp_path / "traj.txt").write_text("\n".join(rows) + "\n")
    ds = ReplicaDataset(tmp_path, intrinsics=frames[0].intrinsics)
    assert len(ds) == 4
    g = ds[3]
    np.testing.assert_array_equal(g.color, frames[3].color)
    np.testing.assert_allclose(g.depth, frames[3].depth, atol=1 / 6553.5 + 1e-6)
    assert g.T_world_cam is not None and frames[3].T_world_cam is not None
    np.testing.assert_allclose(g.T_world_cam, frames[3].T_world_cam, atol=1e-8)
    (tmp_path / "traj.txt").write_text("1 2 3\n")
    with pytest.raises(DatasetError, match="16 numbers"):
        ReplicaDataset(tmp_path)


def test_synthetic_depth_instances_and_noise() -> None:
    K = Intrinsics(width=40, height=30, fx=30, fy=30, cx=19.5, cy=14.5)
    # camera at the room centre looking straight down at the floor: depth = height everywhere off-object
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [3.0, 1.6, 1.5]
    ds = SyntheticDataset(intrinsics=K, trajectory=[T])
    f = ds[0]
    assert f.instance is not None
    floor = f.instance == 0
    assert floor.mean() > 0.5
    np.testing.assert_allclose(f.depth[floor], 1.5, atol=1e-4)
    labels = {o.id + 1: o.label for o in ds.layout.objects}
    assert set(np.unique(f.instance)) - {0} <= set(labels)
    noisy = SyntheticDataset(intrinsics=K, trajectory=[T], noise=DepthNoise(quantum=0))[0]
    err = (noisy.depth - f.depth)[floor]
    sigma = 0.001 + 0.0025 * 1.5**2
    assert 0.6 * sigma < err.std() < 1.4 * sigma


def test_bundled_layout_has_duplicates(tiny_synthetic: SyntheticDataset) -> None:
    labels = [o.label for o in tiny_synthetic.layout.objects]
    assert 10 <= len(labels) <= 15
    assert len(set(labels)) < len(labels)


def test_intrinsics_scaled() -> None:
    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5)
    k2 = K.scaled(160, 120)
    assert (k2.fx, k2.cx, k2.cy) == (131.25, 79.5, 59.5)
