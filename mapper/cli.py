"""``cogreal map DATASET --preset NAME [--pose-source external|tracker|auto] --out DIR``; ``cogreal map ros2
--color TOPIC --depth TOPIC --info TOPIC --pose TOPIC [--out DIR]`` maps live ROS 2 input instead
(``mapper.ros2._cli``).

Writes ``mesh.ply`` (TSDF), ``gaussians.ply`` (3DGS), ``trajectory.txt`` (TUM format), comparison images
``compare_<frame>.png`` (observed | TSDF colour | Gaussians over TSDF) and ``metrics.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ._config import MapperConfig, load_preset, preset_names
from ._device import DevicePlan, select_device
from ._errors import ConfigError, MapperError
from ._geometry import tq_from_pose
from ._mapper import EvalResult, Mapper
from ._poses import ExternalPoses, PoseSourceKind
from .datasets import SequenceDataset, open_dataset
from .gaussians import GaussianMapper
from .localization import JumpSpec, OutageDataset, OutagePlan, parse_outage, primary_trajectory


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", help="dataset folder or bag, a layout .json, 'synthetic', or 'ros2' (live ROS 2 topics)"
    )
    parser.add_argument(
        "--preset", default=None, help=f"one of {', '.join(preset_names())} (default: by kind)"
    )
    parser.add_argument("--pose-source", choices=[k.value for k in PoseSourceKind], default=None)
    parser.add_argument("--out", default=None, type=Path, help="output folder (required but for ros2)")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--stride", type=int, default=None)
    parser.add_argument(
        "--optimise-steps", type=int, default=None, help="optimisation steps after ingest (preset's)"
    )
    parser.add_argument(
        "--optimise-seconds",
        type=float,
        default=None,
        help="wall-clock cap on the optimisation after ingest (the result then depends on the load)",
    )
    parser.add_argument(
        "--schedule",
        choices=["recording", "realtime"],
        default=None,
        help="recording (default): every view taken in, a fixed number of optimiser steps per frame, "
        "independent of the machine's load; realtime: the live pipeline's optimiser thread (drops views "
        "it cannot take in)",
    )
    parser.add_argument("--voxel-size", type=float, default=None)
    parser.add_argument("--weighting", choices=["noise", "uniform"], default=None)
    parser.add_argument("--no-gaussians", action="store_true")
    parser.add_argument("--time-offset", type=float, default=None, help="external pose time offset, s")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--outage",
        default=None,
        metavar="D@T0",
        help="simulate a primary pose outage of D s from T0 s (e.g. 10@2.0); implies --pose-source shadow",
    )
    parser.add_argument(
        "--outage-blank-shadow", action="store_true", help="blank the shadow tracker in the outage too"
    )
    parser.add_argument(
        "--outage-jump", default=None, metavar="M@T", help="inject a wrong primary pose: M metres at T s"
    )
    parser.add_argument(
        "--device",
        choices=["auto", "cpu", "cuda"],
        default=None,
        help="cuda: gsplat + torch CUDA (+ Open3D CUDA when built with it), fails at once without them; "
        "default: the preset's (CPU rasterizer)",
    )
    from .semantics import _cli as semantics_cli

    semantics_cli.add_arguments(parser)
    from .ros2 import _cli as ros2_cli

    ros2_cli.add_arguments(parser)


def _config(args: argparse.Namespace) -> MapperConfig:
    name = args.preset
    if name is None:
        from .datasets import detect_kind

        spec = str(args.dataset)
        kind = "synthetic" if spec.startswith("synthetic") else detect_kind(Path(spec))
        name = {"redwood": "icl"}.get(kind, kind if kind in preset_names() else "icl")
    over: dict[str, Any] = {}
    if args.pose_source:
        over.setdefault("pose", {})["source"] = args.pose_source
    elif getattr(args, "outage", None) or getattr(args, "outage_jump", None):
        over.setdefault("pose", {})["source"] = PoseSourceKind.SHADOW.value
    if args.time_offset is not None:
        over.setdefault("pose", {})["time_offset"] = args.time_offset
    if args.max_frames:
        over.setdefault("dataset", {})["max_frames"] = args.max_frames
    if args.stride:
        over.setdefault("dataset", {})["stride"] = args.stride
    if args.optimise_seconds is not None:
        over.setdefault("eval", {})["final_optimise_seconds"] = args.optimise_seconds
    if args.optimise_steps is not None:
        over.setdefault("eval", {})["final_optimise_steps"] = args.optimise_steps
    if args.schedule is not None:
        over.setdefault("eval", {})["schedule"] = args.schedule
    if args.voxel_size:
        over.setdefault("fusion", {})["voxel_size"] = args.voxel_size
    if args.weighting:
        over.setdefault("fusion", {})["weighting"] = args.weighting
    if args.no_gaussians:
        over.setdefault("gaussians", {})["enabled"] = False
    plan = _device_plan(args)
    if plan is not None:
        for section, values in plan.overrides().items():
            over.setdefault(section, {}).update(values)
    return load_preset(name, over)


def _device_plan(args: argparse.Namespace) -> DevicePlan | None:
    """The ``--device`` plan (None: not given); a ``ConfigError`` naming what is missing for ``cuda``."""
    requested = getattr(args, "device", None)
    if requested is None:
        return None
    if getattr(args, "_device_plan", None) is None:
        args._device_plan = select_device(requested)
    plan: DevicePlan = args._device_plan
    return plan


def outage_plan(args: argparse.Namespace) -> OutagePlan | None:
    """The ``--outage`` / ``--outage-blank-shadow`` / ``--outage-jump`` flags as a plan (None: no outage)."""
    jump = None
    if getattr(args, "outage_jump", None):
        j = parse_outage(args.outage_jump)  # the same "A@B" shape: metres @ seconds
        jump = JumpSpec(at_s=j.start_s, offset_m=(j.duration_s, 0.0, 0.0))
    if getattr(args, "outage", None):
        return parse_outage(args.outage, blank_shadow=bool(args.outage_blank_shadow), jump=jump)
    if jump is not None:  # a jump alone: the outage window is put past the end
        return OutagePlan(start_s=1e6, duration_s=1.0, jump=jump)
    return None


def build(
    spec: str, config: MapperConfig, device: str = "cpu", outage: OutagePlan | None = None
) -> tuple[SequenceDataset | OutageDataset, Mapper]:
    d = config.dataset
    ds: SequenceDataset | OutageDataset = open_dataset(
        spec,
        kind=d.kind,
        intrinsics=config.camera.intrinsics,
        synthetic_frames=d.synthetic_frames,
        synthetic_size=(d.synthetic_width, d.synthetic_height),
        synthetic_noise=d.synthetic_noise,
    )
    external = None
    if outage is not None:
        if outage.duration_s <= config.pose.max_gap:
            raise ConfigError(
                "outage",
                f"{outage.duration_s} s is not longer than pose.max_gap {config.pose.max_gap} s: the primary "
                "would be interpolated across it",
            )
        ds = OutageDataset(ds, outage)
    ref = primary_trajectory(ds)
    if config.pose.external_file:
        external = ExternalPoses.from_file(
            config.pose.external_file,
            time_offset=config.pose.time_offset,
            max_gap=config.pose.max_gap,
            T_x_cam=np.array(config.camera.T_body_cam),
        )
    elif ref and config.pose.source is not PoseSourceKind.TRACKER:
        external = ExternalPoses(list(ref), config.pose.time_offset, config.pose.max_gap)
    blank = ds.shadow_blanked if isinstance(ds, OutageDataset) else None
    return ds, Mapper(config, ds.intrinsics, external, rasterizer_device=device, shadow_blank=blank)


def frame_indices(n: int, config: MapperConfig) -> list[int]:
    idx = list(range(0, n, config.dataset.stride))
    return idx[: config.dataset.max_frames] if config.dataset.max_frames else idx


def final_optimise(gaussians: GaussianMapper, config: MapperConfig) -> int:
    """The optimisation after ingest: ``eval.final_optimise_steps`` steps, stopped early only by an
    explicit ``eval.final_optimise_seconds`` cap; returns the steps taken."""
    e = config.eval
    cap = math.inf if e.final_optimise_seconds is None else e.final_optimise_seconds
    return gaussians.optimise_for(cap, max_steps=e.final_optimise_steps)


def save_comparison(path: Path, obs: np.ndarray, tsdf: np.ndarray, gs: np.ndarray) -> None:
    import cv2

    row = np.concatenate([obs, tsdf, gs], axis=1)
    img = (np.clip(row, 0, 1) * 255).round().astype(np.uint8)
    img = cv2.resize(img, (img.shape[1] * 2, img.shape[0] * 2), interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(path), img[:, :, ::-1])


def map_dataset(
    spec: str,
    config: MapperConfig,
    out: Path,
    progress: bool = True,
    plan: DevicePlan | None = None,
    outage: OutagePlan | None = None,
) -> dict[str, Any]:
    """Run the whole pipeline and write the outputs; returns the metrics written to ``metrics.json``."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    ds, mapper = build(spec, config, plan.torch_device if plan is not None else "cpu", outage)
    idx = frame_indices(len(ds), config)
    wall0 = time.perf_counter()
    recording = config.eval.schedule == "recording"
    if not recording:
        mapper.start()
    feed = mapper.ingest_recorded if recording else mapper.ingest
    t0 = time.perf_counter()
    for i in tqdm(idx, desc=f"map {ds.name}", unit="frame", disable=not progress):
        feed(ds[i])
    mapper.timings.ingest_s = time.perf_counter() - t0 - mapper.timings.gaussians_s
    mapper.stop()
    steps_online = mapper.gaussians.stats.steps if mapper.gaussians else 0
    t_opt = time.perf_counter()
    if mapper.gaussians is not None:
        final_optimise(mapper.gaussians, config)
    final_opt_s = time.perf_counter() - t_opt
    ev: EvalResult | None = mapper.evaluate(images=config.eval.comparison_images)
    triangles = mapper.save_mesh(out / "mesh.ply")
    n_gauss = mapper.save_gaussians(out / "gaussians.ply")
    with open(out / "trajectory.txt", "w") as fh:
        for _, t, T in mapper.trajectory:
            tt, q = tq_from_pose(T)
            fh.write(f"{t:.6f} " + " ".join(f"{v:.7f}" for v in [*tt, *q]) + "\n")
    if ev is not None:
        for index, obs, base, gs in ev.images:
            save_comparison(out / f"compare_{index:05d}.png", obs, base, gs)
    fps = mapper.fps()
    gs_stats = mapper.gaussians.stats if mapper.gaussians else None
    metrics: dict[str, Any] = {
        "dataset": ds.name,
        "preset": config.preset,
        "frames": mapper.timings.frames,
        "frames_skipped": mapper.timings.skipped,
        "fps": {"ingest": round(fps["ingest"], 2), "tracking_fusion": round(fps["tracking_fusion"], 2)},
        "tracking_ms": round(fps["tracking_ms"], 2),
        "fusion_ms": round(fps["fusion_ms"], 2),
        "pose_source": config.pose.source.value,
        "pose_counts": mapper.poses.counts,
        "psnr": None if ev is None else round(ev.psnr, 3),
        "ssim": None if ev is None else round(ev.ssim, 4),
        "psnr_tsdf_baseline": None if ev is None else round(ev.psnr_tsdf_baseline, 3),
        "ssim_tsdf_baseline": None if ev is None else round(ev.ssim_tsdf_baseline, 4),
        "psnr_surface": None if ev is None else round(ev.psnr_surface, 3),
        "psnr_tsdf_baseline_surface": None if ev is None else round(ev.psnr_tsdf_surface, 3),
        "heldout_views": 0 if ev is None else ev.views,
        **({} if ev is None else ev.gain_summary()),
        "psnr_gain_per_view": None if ev is None else [round(x, 3) for x in ev.gains],
        "eval_resolution": [config.gaussians.render_width, config.gaussians.render_height],
        "gaussians": n_gauss,
        "gaussian_steps": 0 if gs_stats is None else gs_stats.steps,
        "gaussian_steps_during_ingest": steps_online,
        "schedule": config.eval.schedule,
        "gaussian_views": 0 if gs_stats is None else gs_stats.views,
        "gaussian_take_in_s": round(mapper.timings.gaussians_s, 2),
        "gaussian_dropped_frames": 0 if gs_stats is None else gs_stats.dropped_frames,
        "gaussian_pruned": 0 if gs_stats is None else gs_stats.pruned,
        "gaussian_pruned_harmful": 0 if gs_stats is None else gs_stats.pruned_harmful,
        "gaussian_densified": 0 if gs_stats is None else gs_stats.densified,
        "gaussian_rasterizer": None if mapper.gaussians is None else mapper.gaussians.rasterizer.name,
        "final_optimise_s": round(final_opt_s, 2),
        "wall_s": round(time.perf_counter() - wall0, 2),
        "ate_cm": None if (a := mapper.ate_cm()) is None else round(a, 3),
        "mesh_triangles": triangles,
        "voxel_size": config.fusion.voxel_size,
        "weighting": config.fusion.weighting,
        "peak_memory_mb": round(mapper.peak_memory_mb(), 1),
        "device": None if plan is None else plan.model_dump(mode="json"),
    }
    if mapper.localizer is not None:
        metrics["localization"] = localization_metrics(mapper, outage)
        with open(out / "pose_sources.csv", "w") as fh:
            fh.write("index,source,confidence\n")
            for index, src, conf in mapper.pose_log:
                fh.write(f"{index},{src},{conf:.4f}\n")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


def localization_metrics(mapper: Mapper, outage: OutagePlan | None) -> dict[str, Any]:
    loc = mapper.localizer
    assert loc is not None
    ms = loc.reloc_ms
    return {
        "outage": None if outage is None else outage.model_dump(mode="json"),
        "counts": dict(loc.counts),
        "frames_not_localized": mapper.timings.not_localized,
        "final_state": loc.state.value,
        "keyframes": len(loc.db),
        "handback_corrections_cm": [round(v, 3) for v in loc.corrections_cm],
        "reloc_ms_p50": None if not ms else round(float(np.percentile(ms, 50)), 2),
        "events": [
            {"index": e.index, "t": round(e.timestamp, 3), "kind": e.kind, **e.detail} for e in loc.events
        ],
        "map_resets": mapper.map_resets,
    }


def run(args: argparse.Namespace) -> int:
    if str(args.dataset) == "ros2":
        from .ros2 import _cli as ros2_cli

        return ros2_cli.run(args)
    if args.out is None:
        print("cogreal map: --out DIR is required (but for 'ros2')", file=sys.stderr)
        return 2
    try:
        config = _config(args)
        metrics = map_dataset(
            str(args.dataset),
            config,
            args.out,
            progress=not args.no_progress,
            plan=_device_plan(args),
            outage=outage_plan(args),
        )
        if getattr(args, "semantics", False):
            from .semantics import _cli as semantics_cli

            metrics = semantics_cli.run(args, config, args.out, metrics)
    except MapperError as exc:
        print(f"cogreal map: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: metrics[k] for k in ("frames", "fps", "psnr", "psnr_tsdf_baseline", "gaussians",
                                               "ate_cm")}))  # fmt: skip
    return 0
