"""Map-continuous localization: outage wrapper, shadow take-over / hand-back, jump rejection, the
shadow's drift corrected against the keyframes (and its ICP pinned to a slow reference), keyframe
relocalisation of a kidnapped frame, and the outage policy (nothing fused while not localized)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mapper import ConfigError, ExternalPoses, Mapper, TrackResult, load_preset
from mapper.datasets import DepthNoise, Frame, Intrinsics, OrbitTrajectory, PoseSample, SyntheticDataset
from mapper.localization import (
    AnchorConfig,
    JumpSpec,
    KeyframeDB,
    LocalizationConfig,
    Localizer,
    OutageDataset,
    OutagePlan,
    Relocalizer,
    ShadowAnchor,
    anchor_correction,
    icp_point_to_plane_reference,
    parse_outage,
    primary_trajectory,
    translation_constraint,
)

K = Intrinsics(width=200, height=150, fx=164.0, fy=164.0, cx=99.5, cy=74.5)
N = 96  # 3.2 s at 30 fps


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    ds = SyntheticDataset(intrinsics=K, trajectory=OrbitTrajectory(frames=240), noise=DepthNoise())
    return [ds[i] for i in range(N)]


class _Frames:
    """A dataset over pre-rendered frames (tests render once)."""

    name = "frames"
    fps = 30.0

    def __init__(self, frames: list[Frame]) -> None:
        self.frames = frames
        self.intrinsics = frames[0].intrinsics

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> Frame:
        return self.frames[i]

    def reference_trajectory(self) -> list[PoseSample]:
        return [PoseSample(timestamp=f.timestamp, T=f.T_world_cam) for f in self.frames]


def _mapper(ds: OutageDataset) -> Mapper:
    cfg = load_preset("synthetic", {"pose": {"source": "shadow"}, "gaussians": {"enabled": False}})
    external = ExternalPoses(primary_trajectory(ds), 0.0, 0.1)
    return Mapper(cfg, ds.intrinsics, external, shadow_blank=ds.shadow_blanked)


def _extra_motion_cm(Ta: np.ndarray, Tb: np.ndarray, Ra: np.ndarray, Rb: np.ndarray) -> float:
    """How much more the estimate moved between two frames than the reference did (the jump)."""
    return float(100 * np.linalg.norm((Tb[:3, 3] - Ta[:3, 3]) - (Rb[:3, 3] - Ra[:3, 3])))


def test_outage_wrapper_drops_the_window_and_injects_the_jump(frames: list[Frame]) -> None:
    inner = _Frames(frames)
    plan = OutagePlan(start_s=1.0, duration_s=0.5, blank_shadow=True, jump=JumpSpec(at_s=0.2, duration_s=0.1))
    ds = OutageDataset(inner, plan)
    prim = {round(s.timestamp * 30): s.T for s in ds.primary_trajectory()}
    assert 29 in prim and 30 not in prim and 45 not in prim and 46 in prim
    assert np.allclose(prim[6][:3, 3] - frames[6].T_world_cam[:3, 3], (0.3, 0, 0))  # jumped
    assert np.allclose(prim[10], frames[10].T_world_cam)
    assert ds.shadow_blanked(1.2) and not ds.shadow_blanked(0.9)
    assert ds[3] is frames[3] and len(ds) == N
    assert len(ds.reference_trajectory()) == N  # the truth keeps every pose
    assert parse_outage("10@2.0") == OutagePlan(start_s=2.0, duration_s=10.0)
    for bad in ("10", "a@b", "-1@2", "0@1"):
        with pytest.raises(ConfigError) as e:
            parse_outage(bad)
        assert e.value.field == "outage"


def test_shadow_takes_over_and_hands_back_without_a_jump(frames: list[Frame]) -> None:
    ds = OutageDataset(_Frames(frames), OutagePlan(start_s=1.0, duration_s=1.0))
    m = _mapper(ds)
    est: dict[int, np.ndarray] = {}
    srcs: dict[int, str] = {}
    stats_in_window = None
    for i in range(N):
        r = m.ingest(ds[i])
        assert r.pose is not None, f"frame {i} not localized"
        est[i], srcs[i] = r.pose.T_world_cam, r.pose.source
        if i == 45:
            stats_in_window = m.scene_model(1).mapper
    assert {srcs[i] for i in range(30, 61)} == {"shadow"}
    assert srcs[29] == "external" and srcs[N - 1] == "external"
    assert stats_in_window is not None
    assert stats_in_window.pose_source == "shadow" and stats_in_window.localization_state == "outage"
    assert stats_in_window.localized
    ref = {i: frames[i].T_world_cam for i in range(N)}
    jump = {i: _extra_motion_cm(est[i - 1], est[i], ref[i - 1], ref[i]) for i in range(1, N)}
    loc = m.localizer
    assert loc is not None
    (take,) = [e.index for e in loc.events if e.kind == "takeover"]
    (back,) = [e.index for e in loc.events if e.kind == "handback"]
    assert take == 30 and 61 <= back <= 70
    assert jump[take] < 1.0, jump[take]  # take-over: the shadow continues from the last primary pose
    handback = [jump[i] for i in range(back, min(N, back + 31))]
    assert max(handback) < 1.0, handback  # hand-back: the correction is blended out
    assert max(jump.values()) < 1.5  # and nothing else jumps either (shadow frame-to-frame noise)
    errs = [100 * np.linalg.norm(est[i][:3, 3] - ref[i][:3, 3]) for i in range(30, 61)]
    assert max(errs) < 3.0
    kinds = [e.kind for e in loc.events]
    assert "takeover" in kinds and "handback" in kinds
    assert loc.state.value == "nominal" and m.map_resets == 0
    assert m.fusion.frames == N  # every frame fused: the map was never reset
    final = m.scene_model(2).mapper
    assert final.pose_source == "external" and final.localized


def test_handback_snap_reports_the_correction(frames: list[Frame]) -> None:
    ds = OutageDataset(_Frames(frames[:80]), OutagePlan(start_s=0.5, duration_s=1.2))
    cfg = load_preset(
        "synthetic",
        {"pose": {"source": "shadow", "localization": {"handback": "snap"}}, "gaussians": {"enabled": False}},
    )
    m = Mapper(cfg, K, ExternalPoses(primary_trajectory(ds), 0.0, 0.1), shadow_blank=ds.shadow_blanked)
    for i in range(80):
        m.ingest(ds[i])
    loc = m.localizer
    assert loc is not None
    hb = [e for e in loc.events if e.kind == "handback"]
    assert len(hb) == 1 and hb[0].detail["mode"] == "snap"
    assert float(hb[0].detail["correction_cm"]) == pytest.approx(loc.corrections_cm[0], abs=1e-3)
    assert m.map_resets == 0


def test_wrong_primary_jump_is_rejected(frames: list[Frame]) -> None:
    jump = JumpSpec(at_s=1.0, duration_s=0.3, offset_m=(0.25, -0.1, 0.0))
    ds = OutageDataset(_Frames(frames[:70]), OutagePlan(start_s=100.0, duration_s=1.0, jump=jump))
    m = _mapper(ds)
    for i in range(70):
        f = ds[i]
        r = m.ingest(f)
        assert r.pose is not None
        err = 100 * np.linalg.norm(r.pose.T_world_cam[:3, 3] - f.T_world_cam[:3, 3])
        if ds.jumped(f.timestamp):
            assert r.pose.source == "shadow"
        assert err < 2.0, (i, err)  # the map never saw the 25 cm jump
    loc = m.localizer
    assert loc is not None
    assert loc.counts["primary_rejected"] >= 1 and loc.counts["handbacks"] == 1
    jumped = sum(ds.jumped(f.timestamp) for f in frames[:70])
    # the shadow covers the jump, then return_frames - 1 more frames until the primary is consistent again
    assert jumped <= loc.counts["shadow"] <= jumped + loc.config.return_frames
    assert loc.state.value in ("nominal", "handback")


class _Drifting:
    """The shadow tracker with a known drift added to its output from frame ``start`` on: ``v`` m/s
    along ``axis`` (its own state is untouched, as a visual odometry's drift would not be seen by it)."""

    def __init__(self, inner: Any, start: int, v: float, axis: tuple[float, float, float]) -> None:
        self.inner, self.start, self.v, self.axis = inner, start, v, np.asarray(axis)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def track(self, color: np.ndarray, depth: np.ndarray, index: int = 0) -> TrackResult:
        r: TrackResult = self.inner.track(color, depth, index)
        if r.T_world_cam is None or index < self.start:
            return r
        T = r.T_world_cam.copy()
        T[:3, 3] += self.axis * self.v * (index - self.start) / 30.0
        return dataclasses.replace(r, T_world_cam=T)


def _there_and_back(frames: list[Frame], n: int) -> list[Frame]:
    """The first ``n`` frames, then the same views in reverse (re-stamped): a return through mapped space."""
    seq = frames[:n] + frames[n - 1 :: -1]
    return [f.model_copy(update={"index": k, "timestamp": k / 30.0}) for k, f in enumerate(seq)]


def _run_drifting(frames: list[Frame], anchor: AnchorConfig) -> tuple[list[float], list[float], Localizer]:
    """Out along the orbit with the primary, back through the same views in an outage with 2 cm/s of
    injected shadow drift: errors in the outage, and each frame's extra motion over the reference."""
    seq = _there_and_back(frames, 60)
    ds = OutageDataset(_Frames(seq), OutagePlan(start_s=2.0, duration_s=5.0))
    cfg = LocalizationConfig(anchor=anchor, drift_m_per_s=0.03)  # how fast this shadow may drift
    loc = Localizer(K, cfg, ExternalPoses(primary_trajectory(ds), 0.0, 0.1))
    loc.shadow = _Drifting(loc.shadow, 60, 0.02, (0.0, 0.6, 0.8))  # type: ignore[assignment]
    errs, jumps = [], []
    prev: tuple[np.ndarray, np.ndarray] | None = None
    for f in seq:
        p = loc.estimate(f)
        assert p is not None and f.T_world_cam is not None
        if ds.plan.in_window(f.timestamp):
            assert p.source == "shadow"
            errs.append(100 * float(np.linalg.norm(p.T_world_cam[:3, 3] - f.T_world_cam[:3, 3])))
        if prev is not None:
            jumps.append(_extra_motion_cm(prev[0], p.T_world_cam, prev[1], f.T_world_cam))
        prev = (p.T_world_cam, f.T_world_cam)
    return errs, jumps, loc


def test_shadow_drift_is_corrected_against_the_keyframes(frames: list[Frame]) -> None:
    """A known drift of the shadow (2 cm/s along y and z, which the floor and the far wall constrain)
    through a 2 s outage: uncorrected the error reaches ~6 cm; anchored to the keyframes' clouds it is
    held near 2 cm, and no pose jumps."""
    off, jumps_off, loc_off = _run_drifting(frames, AnchorConfig(enabled=False))
    on, jumps, loc = _run_drifting(frames, AnchorConfig())
    assert loc_off.counts["anchor_attempts"] == 0
    assert np.mean(off[-10:]) > 4.5, off[-10:]  # the injected drift (4 cm) and the shadow's own
    assert loc.counts["anchor_accepted"] >= 0.8 * loc.counts["anchor_attempts"] >= 15
    assert np.mean(on[-10:]) < 2.5 and max(on) < 3.0, on
    assert np.mean(on) < 0.5 * np.mean(off)
    # each anchor moves the camera at most max_step_m: no jump beyond the shadow's frame-to-frame noise
    assert max(loc.anchor_steps_cm) <= 100 * AnchorConfig().max_step_m + 1e-6
    assert max(jumps) < max(jumps_off) + 0.5 and max(jumps) < 1.5, (max(jumps), max(jumps_off))


def test_anchor_gate_refuses_what_the_geometry_or_the_drift_cannot_explain(frames: list[Frame]) -> None:
    db = _database(frames, 30)
    anchor = ShadowAnchor(db)
    q = frames[17]  # between keyframes, a view of the floor and two walls
    assert q.T_world_cam is not None
    T_off = q.T_world_cam.copy()
    T_off[:3, 3] += (0.02, -0.015, 0.01)  # 2.7 cm of drift
    r = anchor.register(q.depth, T_off, slack_m=0.05)
    assert r.accepted, r.reason
    assert r.T_world_cam is not None and r.constrained_dims == 3
    assert 100 * np.linalg.norm(r.T_world_cam[:3, 3] - q.T_world_cam[:3, 3]) < 1.0
    # the same correction when the shadow cannot have drifted that far: refused, reason given
    r2 = anchor.register(q.depth, T_off, slack_m=0.01)
    assert not r2.accepted and "beyond the drift" in r2.reason
    # the frame sees one flat wall only: no more than its normal is corrected
    wall = np.full(q.depth.shape, 1.5, np.float32)
    r3 = anchor.register(wall, T_off, slack_m=0.05)
    assert r3.constrained_dims <= 1 and (not r3.accepted or r3.constraint < 0.02)
    # a correction is applied a bounded part of the way, about the camera
    cfg = AnchorConfig()
    S, s = anchor_correction(T_off, q.T_world_cam, cfg, cfg.gain)
    moved = 100 * np.linalg.norm((S @ T_off)[:3, 3] - T_off[:3, 3])
    assert s == pytest.approx(min(cfg.gain, cfg.max_step_m / 0.02693), rel=1e-2)
    assert moved == pytest.approx(100 * s * 0.02693, rel=1e-2)


def test_translation_constraint() -> None:
    z = np.tile([0.0, 0.0, 1.0], (100, 1))
    assert translation_constraint(z) == pytest.approx(0.0, abs=1e-9)  # one plane: degenerate
    corner = np.concatenate([np.tile(v, (100, 1)) for v in np.eye(3)])
    assert translation_constraint(corner) == pytest.approx(1 / 3)
    two = corner[:200]
    assert translation_constraint(two) == pytest.approx(0.0, abs=1e-9)  # a corridor: slides along it


def test_anchor_icp_matches_the_slow_reference(frames: list[Frame]) -> None:
    """Open3D's point-to-plane ICP (the fast path) against the numpy / scipy reference."""
    import open3d as o3d

    db = _database(frames, 30)
    anchor = ShadowAnchor(db)
    q = frames[17]
    assert q.T_world_cam is not None
    kfs = db.nearest(q.T_world_cam, 3)
    tgt = o3d.geometry.PointCloud()
    for k, _ in kfs:
        tgt += k.cloud
    src = anchor.source_points(q.depth)
    rng = np.random.default_rng(3)
    for _ in range(3):
        T0 = q.T_world_cam.copy()
        T0[:3, 3] += rng.uniform(-0.03, 0.03, 3)
        reg = o3d.pipelines.registration
        r = reg.registration_icp(
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)), tgt, 0.05, T0,
            reg.TransformationEstimationPointToPlane(), reg.ICPConvergenceCriteria(max_iteration=15),
        )  # fmt: skip
        T_ref, fit, rmse = icp_point_to_plane_reference(
            src, np.asarray(tgt.points), np.asarray(tgt.normals), T0, 0.05, 15
        )
        T_fast = np.asarray(r.transformation)
        assert np.linalg.norm(T_fast[:3, 3] - T_ref[:3, 3]) < 1e-3
        assert (
            np.degrees(np.linalg.norm(Rotation.from_matrix(T_fast[:3, :3].T @ T_ref[:3, :3]).as_rotvec()))
            < 0.05
        )
        assert fit == pytest.approx(r.fitness, abs=0.01) and rmse == pytest.approx(r.inlier_rmse, rel=0.05)
        assert 100 * np.linalg.norm(T_ref[:3, 3] - q.T_world_cam[:3, 3]) < 1.0


def _database(frames: list[Frame], upto: int) -> KeyframeDB:
    db = KeyframeDB(K)
    for f in frames[:upto]:
        assert f.T_world_cam is not None
        if db.needs_keyframe(f.T_world_cam):
            db.add(f.index, f.timestamp, f.color, f.depth, f.T_world_cam)
    return db


@pytest.mark.parametrize("place", ["thumbnail", "bow"])
def test_kidnapped_frame_relocalizes_against_the_right_keyframe(frames: list[Frame], place: str) -> None:
    loc = Localizer(K, LocalizationConfig(), ExternalPoses([], 0.0, 0.1))
    db = _database(frames, 80)
    assert len(db) >= 4
    loc.db = db
    loc.reloc = Relocalizer(db, loc.config.reloc.model_copy(update={"place": place}))
    q = frames[41]  # between keyframes, seen long before the kidnapping
    assert q.T_world_cam is not None
    r = loc.reloc.register(q.color, q.depth)
    assert r.accepted, r.reason
    assert r.T_world_cam is not None
    # 200x150 synthetic views with D455-like noise: a coarse fix (ICL at 640x480: ~0.2 cm, bench/reloc.py)
    assert 100 * np.linalg.norm(r.T_world_cam[:3, 3] - q.T_world_cam[:3, 3]) < 10.0
    best = max(db.keyframes, key=lambda k: db.overlap(k, q.T_world_cam))
    near = sorted(db.keyframes, key=lambda k: -db.overlap(k, q.T_world_cam))[:2]
    assert r.keyframe in {k.id for k in near}, (r.keyframe, best.id)
    # a view of somewhere else (a random texture on a wall 2 m away) is refused
    rng = np.random.default_rng(0)
    noise = np.repeat(np.repeat(rng.integers(0, 255, (38, 50, 3), dtype=np.uint8), 4, 0), 4, 1)[:150, :200]
    wall = np.full(q.depth.shape, 2.0, np.float32)
    assert not loc.reloc.register(np.ascontiguousarray(noise), wall).accepted


def test_kidnapped_frame_through_the_localizer(frames: list[Frame]) -> None:
    """Blank everything, then a frame from another part of the sequence: relocalised, then tracked."""
    prim = [PoseSample(timestamp=f.timestamp, T=f.T_world_cam) for f in frames[:80]]
    loc = Localizer(
        K, LocalizationConfig(), ExternalPoses(prim, 0.0, 0.1), shadow_blank=lambda t: 5.0 <= t < 6
    )
    for f in frames[:80]:
        assert loc.estimate(f) is not None
    blanked = frames[79].model_copy(update={"timestamp": 5.5})
    assert loc.estimate(blanked) is not None or loc.state.value == "not_localized"
    kid = frames[12].model_copy(update={"timestamp": 9.0})  # 3.5 s later, back at the start
    p = loc.estimate(kid)
    assert p is not None and p.source == "reloc"
    assert kid.T_world_cam is not None
    assert 100 * np.linalg.norm(p.T_world_cam[:3, 3] - kid.T_world_cam[:3, 3]) < 10.0
    assert any(e.kind == "relocalized" for e in loc.events)
    nxt = frames[13].model_copy(update={"timestamp": 9.0 + 1 / 30})
    p2 = loc.estimate(nxt)
    assert p2 is not None and p2.source == "shadow"  # the shadow tracker was re-seeded by the relocalisation


def test_no_frame_is_fused_while_not_localized(frames: list[Frame]) -> None:
    ds = OutageDataset(_Frames(frames[:60]), OutagePlan(start_s=1.0, duration_s=0.6, blank_shadow=True))
    m = _mapper(ds)
    grey = np.full_like(frames[0].color, 128)
    fused_before = None
    for i in range(60):
        f = ds[i]
        if ds.plan.in_window(f.timestamp):  # the camera sees nothing it could relocalise on
            f = f.model_copy(update={"color": grey, "depth": np.zeros_like(f.depth)})
            if fused_before is None:
                fused_before = m.fusion.frames
        r = m.ingest(f)
        if ds.plan.in_window(f.timestamp):
            assert r.pose is None and not r.supervised
            sm = m.scene_model(1).mapper
            assert not sm.localized and sm.localization_state == "not_localized" and sm.pose_source == "none"
            assert m.fusion.frames == fused_before
    in_window = sum(ds.plan.in_window(f.timestamp) for f in frames[:60])
    nl = m.timings.not_localized
    # the window, plus the primary's first return_frames samples (unverified: no witness to check them)
    assert in_window <= nl <= in_window + m.config.pose.localization.return_frames
    assert m.fusion.frames == 60 - nl
    assert m.scene_model(2).mapper.frames_not_localized == nl
    assert m.scene_model(2).mapper.localized  # the primary came back


def test_cli_outage_flag(tmp_path: Path) -> None:
    import argparse

    from mapper.cli import add_arguments, run

    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / "o"
    args = p.parse_args(
        ["synthetic", "--outage", "0.7@0.2", "--max-frames", "33", "--no-gaussians", "--no-progress",
         "--optimise-seconds", "0", "--out", str(out)]
    )  # fmt: skip
    assert run(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    loc = m["localization"]
    assert m["pose_source"] == "shadow" and loc["outage"]["duration_s"] == 0.7
    assert loc["counts"]["shadow"] + loc["counts"]["reloc"] >= 8 and loc["map_resets"] == 0
    assert (out / "pose_sources.csv").read_text().count("shadow") >= 8
    for spec in ("ten@2", "0.2@1"):  # not a number; shorter than the primary's max_gap
        assert run(p.parse_args(["synthetic", "--outage", spec, "--out", str(out)])) == 2


@pytest.mark.parametrize("stride", [2])
def test_icl_outage_shadow(stride: int, icl_root: Path) -> None:
    from mapper.datasets import RedwoodDataset

    ds = RedwoodDataset(icl_root)
    idx = list(range(0, 120, stride))
    fs = [ds[i].model_copy(update={"index": k, "timestamp": k * stride / 30.0}) for k, i in enumerate(idx)]
    od = OutageDataset(_Frames(fs), OutagePlan(start_s=1.0, duration_s=2.0))
    cfg = load_preset("icl", {"pose": {"source": "shadow"}, "gaussians": {"enabled": False}})
    m = Mapper(cfg, ds.intrinsics, ExternalPoses(primary_trajectory(od), 0.0, 0.1))
    errs = []
    for f in fs:
        r = m.ingest(f)
        assert r.pose is not None and f.T_world_cam is not None
        if od.plan.in_window(f.timestamp):
            errs.append(100 * np.linalg.norm(r.pose.T_world_cam[:3, 3] - f.T_world_cam[:3, 3]))
    assert errs and float(np.mean(errs)) < 3.0
