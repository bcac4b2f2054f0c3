"""End to end on a tiny synthetic sequence: mapper, background optimisation, evaluation, publishing
hook, and the ``cogreal map`` command."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from mapper import ConfigError, Mapper, load_preset, preset_names
from mapper.cli import add_arguments, run
from mapper.datasets import SyntheticDataset
from mapper.gaussians import GaussianModel
from scene_model import SceneModel

TINY = {
    "fusion": {"voxel_size": 0.05},
    "gaussians": {
        "render_width": 40,
        "render_height": 30,
        "max_gaussians": 3000,
        "keyframe_every": 2,
        "reseed_every": 1000,
        "prune_every": 1000,
    },
    "pose": {"source": "external"},
    "eval": {"holdout_every": 4, "final_optimise_seconds": 0.0},
}


def test_presets_are_data() -> None:
    assert {"icl", "tum", "replica", "synthetic"} <= set(preset_names())
    assert load_preset("icl").camera.intrinsics is not None
    with pytest.raises(ConfigError, match="preset"):
        load_preset("nope")
    with pytest.raises(ConfigError, match="voxel_size"):
        load_preset("icl", {"fusion": {"voxel_size": -1}})


def test_mapper_optimises_in_background_and_publishes(tiny_synthetic: SyntheticDataset) -> None:
    from mapper import ExternalPoses

    cfg = load_preset("synthetic", TINY)
    ref = tiny_synthetic.reference_trajectory()
    assert ref is not None
    m = Mapper(cfg, tiny_synthetic.intrinsics, ExternalPoses(list(ref)))
    m.start()
    results = [m.ingest(f) for f in tiny_synthetic]
    g = m.gaussians
    assert g is not None
    deadline = time.time() + 30
    while g.stats.steps < 10 and time.time() < deadline:
        time.sleep(0.05)
    m.stop()
    assert [r.held_out for r in results] == [i % 4 == 3 for i in range(len(tiny_synthetic))]
    assert not any(r.supervised for r in results if r.held_out)
    assert g.stats.views == sum(r.supervised for r in results)  # every supervision frame processed
    assert g.stats.seeded > 0 and g.stats.steps >= 10  # the thread optimised while frames came in

    def keyframe_loss() -> float:
        errs = []
        for kf in g.keyframes:
            assert kf.base is not None
            out = g.render(kf.T_world_cam, kf.base).color
            errs.append(float(((out - kf.color).abs().mean(-1) * kf.valid).sum() / kf.valid.sum()))
        return float(np.mean(errs))

    before = keyframe_loss()
    assert g.optimise_for(60, max_steps=40) == 40
    assert keyframe_loss() < before  # optimisation reduces the photometric error on its views
    ev = m.evaluate(images=1)
    assert ev is not None and ev.views == 3 and len(ev.images) == 1
    assert np.isfinite(ev.psnr) and np.isfinite(ev.psnr_tsdf_baseline)
    assert m.ate_cm() == pytest.approx(0.0, abs=1e-6)
    sm = m.scene_model(version=3)
    assert isinstance(sm, SceneModel) and sm.version == 3
    assert sm.gaussian_count == len(g.model) > 0
    assert sm.mapper.frames == len(tiny_synthetic) and sm.mapper.pose_source == "external"
    room = tiny_synthetic.layout.room
    lo, hi = np.array(sm.bounds.aabb.min), np.array(sm.bounds.aabb.max)
    assert np.all(lo >= np.array(room.min) - 0.15) and np.all(hi <= np.array(room.max) + 0.15)
    assert abs(sm.bounds.floor_z - room.min[2]) < 0.1
    cams = np.array([T[:2, 3] for _, _, T in m.trajectory])  # the camera's path lies inside the map
    assert np.all(cams >= lo[:2] - 1e-9) and np.all(cams <= hi[:2] + 1e-9)
    assert sm.robot is not None
    SceneModel.model_validate_json(sm.model_dump_json())


def test_cogreal_map_writes_outputs(tmp_path: Path) -> None:
    import argparse

    layout = tmp_path / "layout.json"
    layout.write_text(SyntheticDataset().layout.model_dump_json())
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = tmp_path / "out"
    args = parser.parse_args(
        [str(layout), "--preset", "synthetic", "--out", str(out), "--max-frames", "10",
         "--optimise-seconds", "1", "--no-progress", "--pose-source", "tracker", "--voxel-size", "0.06"]
    )  # fmt: skip
    # tiny images for speed: override through the preset merge used by the CLI
    import mapper.cli as cli

    orig = cli.load_preset
    cli.load_preset = lambda name, over=None: orig(  # type: ignore[assignment]
        name,
        {**(over or {}), "dataset": {**(over or {}).get("dataset", {}), "synthetic_width": 320,
                                     "synthetic_height": 240, "synthetic_frames": 200},
         "gaussians": {"render_width": 40, "render_height": 30}, "eval": {**(over or {}).get("eval", {}),
                                                                           "holdout_every": 4}},
    )  # fmt: skip
    try:
        assert run(args) == 0
    finally:
        cli.load_preset = orig  # type: ignore[assignment]
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "frames",
        "fps",
        "psnr",
        "ssim",
        "psnr_tsdf_baseline",
        "gaussians",
        "ate_cm",
        "peak_memory_mb",
    ):
        assert key in metrics, key
    assert metrics["frames"] + metrics["frames_skipped"] == 10
    assert metrics["fps"]["tracking_fusion"] > 0 and metrics["fps"]["ingest"] > 0
    assert metrics["ate_cm"] is not None and metrics["ate_cm"] < 10
    assert (out / "mesh.ply").stat().st_size > 1000
    g = GaussianModel.load_ply(out / "gaussians.ply")
    assert len(g) == metrics["gaussians"]
    assert list(out.glob("compare_*.png"))
    assert len((out / "trajectory.txt").read_text().splitlines()) == metrics["frames"]


def test_recording_schedule_takes_every_view_with_fixed_steps(tiny_synthetic: SyntheticDataset) -> None:
    """A recording (``eval.schedule='recording'``): no thread, every supervision view taken in after its
    frame with ``steps_per_view`` steps, the final optimisation a step count: two runs learn the same
    Gaussians whatever the machine's load (the thread, live, would take what its clock allows)."""
    from mapper import ExternalPoses
    from mapper.cli import final_optimise

    cfg = load_preset("synthetic", {**TINY, "eval": {"holdout_every": 4, "final_optimise_steps": 7}})
    assert cfg.eval.schedule == "recording" and cfg.eval.final_optimise_seconds is None
    ref = tiny_synthetic.reference_trajectory()
    assert ref is not None

    def once() -> tuple[Mapper, int]:
        m = Mapper(cfg, tiny_synthetic.intrinsics, ExternalPoses(list(ref)))
        results = [m.ingest_recorded(f) for f in tiny_synthetic]
        g = m.gaussians
        assert g is not None and m.timings.gaussians_s > 0
        supervised = sum(r.supervised for r in results)
        assert g.stats.views == supervised and g.stats.dropped_frames == 0
        assert g.stats.steps == cfg.gaussians.steps_per_view * supervised
        assert final_optimise(g, cfg) == 7
        return m, supervised

    a, n = once()
    b, _ = once()
    assert n > 0
    ga, gb = a.gaussians, b.gaussians
    assert ga is not None and gb is not None and len(ga.model) == len(gb.model) > 0
    for f in ga.model.FIELDS:
        assert torch.equal(getattr(ga.model, f), getattr(gb.model, f)), f
    ea, eb = a.evaluate(), b.evaluate()
    assert ea is not None and eb is not None and ea.gains == eb.gains
