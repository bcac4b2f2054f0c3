"""Mapper benchmark on ../shared/data/icl_livingroom1_micro (211 frames, 640x480).

1. Tracking + fusion with the inline tracker vs bare Open3D integration of the same frames, interleaved
   frame by frame in one run (so machine load hits both alike): ms/frame, fps, ratio.
2. Inline tracker ATE against the reference trajectory (rigidly aligned, and unaligned).
3. Intrinsics check: 525 (Open3D's PrimeSense default) vs 481.2/480 (ICL-NUIM's): depth residual and
   TSDF colour PSNR of held-out views fused with each.
4. Gaussians over the TSDF vs TSDF colour alone on held-out views (every 8th frame, never used for
   optimisation), within a stated wall-time budget; comparison images.

Usage: .venv/bin/python bench/mapper.py [--budget 60] [--out out/bench_mapper.json] [--images docs/images]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATA = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"


def bench_tracking_fusion(
    frames: list, K, voxel: float, weighting: str = "noise", tracker: str = "klt", scale: float = 0.5
) -> dict:  # type: ignore[no-untyped-def]
    import open3d as o3d
    import open3d.core as o3c

    from mapper import FusionConfig, PoseManager, PoseSourceKind, TrackerConfig, TSDFFusion, ate_rmse

    bare = o3d.t.geometry.VoxelBlockGrid(
        ("tsdf", "weight", "color"), (o3c.float32, o3c.float32, o3c.float32), ((1), (1), (3)),
        voxel, 8, 40000, o3c.Device("CPU:0"),
    )  # fmt: skip
    Kt = o3c.Tensor.from_numpy(K.matrix())
    ours = TSDFFusion(FusionConfig(voxel_size=voxel, depth_max=4.0, device="CPU:0", weighting=weighting))  # type: ignore[arg-type]
    pm = PoseManager(K, PoseSourceKind.TRACKER, None, TrackerConfig(method=tracker, image_scale=scale))  # type: ignore[arg-type]
    t_bare, t_track, t_fuse, est, ref = [], [], [], [], []
    load_start = round(os.getloadavg()[0], 2)
    c_bare, c_ours = [], []
    for f in frames:
        # bare Open3D: the same frame, the reference pose, native integrate (uint16/uint8 inputs as Open3D's
        # own pipeline feeds them, conversion included)
        c0 = time.process_time()
        t0 = time.perf_counter()
        d = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.round(f.depth * 1000).astype(np.uint16)))
        c = o3d.t.geometry.Image(o3c.Tensor.from_numpy(f.color))
        ext = o3c.Tensor.from_numpy(np.linalg.inv(f.T_world_cam))
        blocks = bare.compute_unique_block_coordinates(d, Kt, ext, 1000.0, 4.0, 4.0)
        bare.integrate(blocks, d, c, Kt, Kt, ext, 1000.0, 4.0, 4.0)
        t1 = time.perf_counter()
        c1 = time.process_time()
        p = pm.estimate(f)
        t2 = time.perf_counter()
        T = p.T_world_cam if p is not None else (est[-1] if est else f.T_world_cam)
        ours.integrate(f.depth, f.color, K, T)
        t3 = time.perf_counter()
        c3 = time.process_time()
        c_bare.append(c1 - c0)
        c_ours.append(c3 - c1)
        t_bare.append(t1 - t0)
        t_track.append(t2 - t1)
        t_fuse.append(t3 - t2)
        est.append(T)
        ref.append(f.T_world_cam)
    # the first frame (numba loads or compiles its kernel, trackers initialise) is reported apart
    ms = lambda a: 1000 * float(np.mean(a[1:]))  # noqa: E731
    ours_ms = ms(np.add(t_track, t_fuse))
    return {
        "voxel_size": voxel,
        "weighting": weighting,
        "tracker": tracker,
        "tracker_image_scale": scale,
        "kernel": ours.config.kernel,
        "first_frame_ms": round(1000 * (t_track[0] + t_fuse[0]), 1),
        "bare_open3d_ms": round(ms(t_bare), 2),
        "tracking_ms": round(ms(t_track), 2),
        "fusion_ms": round(ms(t_fuse), 2),
        "tracking_fusion_ms": round(ours_ms, 2),
        "tracking_fusion_fps": round(1000 / ours_ms, 2),
        "bare_open3d_fps": round(1000 / ms(t_bare), 2),
        "ratio_vs_bare": round(ours_ms / ms(t_bare), 2),
        # CPU time of the whole process (all threads) per frame: less sensitive to other users' load
        "bare_open3d_cpu_ms": round(ms(c_bare), 2),
        "tracking_fusion_cpu_ms": round(ms(c_ours), 2),
        "cpu_ratio_vs_bare": round(ms(c_ours) / ms(c_bare), 2),
        "tracker_lost": pm.counts["lost"],
        "ate_cm_aligned": round(100 * ate_rmse(np.stack(est), np.stack(ref)), 2),
        "ate_cm_unaligned": round(100 * ate_rmse(np.stack(est), np.stack(ref), align=False), 2),
        "cpu_seconds": round(time.process_time(), 1),
        "load_start": load_start,
        "load_end": round(os.getloadavg()[0], 2),
    }


def bench_intrinsics(root: Path) -> dict:
    import cv2

    from mapper import FusionConfig, TSDFFusion, psnr
    from mapper.datasets import Intrinsics, RedwoodDataset

    out = {}
    for name, K in (
        ("525/525", Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5)),
        ("481.2/480", Intrinsics(width=640, height=480, fx=481.2, fy=480.0, cx=319.5, cy=239.5)),
    ):
        ds = RedwoodDataset(root, intrinsics=K)
        fu = TSDFFusion(FusionConfig(voxel_size=0.01, weighting="uniform", device="CPU:0"))
        for i in range(0, len(ds), 3):
            f = ds[i]
            fu.integrate(f.depth, f.color, K, f.T_world_cam)
        Kl = K.scaled(320, 240)
        de, ps = [], []
        for i in range(1, len(ds), 15):
            f = ds[i]
            r = fu.raycast(Kl, f.T_world_cam)
            d = cv2.resize(f.depth, (320, 240), interpolation=cv2.INTER_NEAREST)
            c = cv2.resize(f.color, (320, 240), interpolation=cv2.INTER_AREA) / 255.0
            m = (r.depth > 0) & (d > 0)
            de.append(float(np.median(np.abs(r.depth[m] - d[m]))))
            ps.append(psnr(r.color, c, m))
        out[name] = {
            "median_depth_residual_mm": round(1000 * float(np.mean(de)), 2),
            "tsdf_colour_psnr_db": round(float(np.mean(ps)), 2),
            "active_blocks": fu.active_blocks(),
        }
    return out


def bench_gaussians(root: Path, budget: float, images: Path | None) -> dict:
    from mapper import load_preset
    from mapper.cli import build, save_comparison

    cfg = load_preset("icl", {"pose": {"source": "external"}, "eval": {"final_optimise_seconds": budget}})
    ds, m = build(str(root), cfg)
    t0 = time.perf_counter()
    m.start()
    for i in range(len(ds)):
        m.ingest(ds[i])
    t_ingest = time.perf_counter() - t0
    m.stop()
    g = m.gaussians
    assert g is not None
    steps_ingest = g.stats.steps
    t1 = time.perf_counter()
    g.optimise_for(budget)
    t_opt = time.perf_counter() - t1
    ev = m.evaluate(images=3)
    assert ev is not None
    if images is not None:
        images.mkdir(parents=True, exist_ok=True)
        for k, (_index, obs, base, gs) in enumerate(ev.images):
            save_comparison(images / f"mapper_compare_{k}.png", obs, base, gs)
        m.save_mesh("/tmp/mapper_bench_mesh.ply")
    return {
        "heldout_views": ev.views,
        "eval_resolution": [cfg.gaussians.render_width, cfg.gaussians.render_height],
        "psnr_gaussians": round(ev.psnr, 2),
        "psnr_tsdf": round(ev.psnr_tsdf_baseline, 2),
        "psnr_gain_db": round(ev.psnr - ev.psnr_tsdf_baseline, 2),
        "ssim_gaussians": round(ev.ssim, 4),
        "ssim_tsdf": round(ev.ssim_tsdf_baseline, 4),
        "gaussians": len(g.model),
        "steps_during_ingest": steps_ingest,
        "steps_total": g.stats.steps,
        "ingest_s": round(t_ingest, 1),
        "extra_optimise_s": round(t_opt, 1),
        "wall_s_gaussians": round(t_ingest + t_opt, 1),
        "dropped_frames": g.stats.dropped_frames,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--budget", type=float, default=60.0, help="extra Gaussian optimisation seconds")
    ap.add_argument("--voxel", type=float, nargs="+", default=[0.02, 0.01])
    ap.add_argument("--weighting", nargs="+", default=["noise"], choices=["noise", "uniform"])
    ap.add_argument("--tracker", nargs="+", default=["klt"], choices=["klt", "orb"])
    ap.add_argument("--image-scale", type=float, default=0.5, help="tracker image scale")
    ap.add_argument("--repeat", type=int, default=1, help="run each tracking+fusion config this many times")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_mapper.json")
    ap.add_argument("--images", type=Path, default=None)
    ap.add_argument("--skip", nargs="*", default=[], choices=["tracking", "intrinsics", "gaussians"])
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not args.data.is_dir():
        print(f"skip: {args.data} is absent (see ../shared/data/README.md)")
        return 0
    from mapper.datasets import RedwoodDataset

    ds = RedwoodDataset(args.data)
    frames = [ds[i] for i in range(len(ds))]
    res: dict = {"frames": len(frames), "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    if "tracking" not in args.skip:
        res["tracking_fusion"] = [
            bench_tracking_fusion(frames, ds.intrinsics, v, w, t, args.image_scale)
            for _ in range(args.repeat)
            for v in args.voxel
            for w in args.weighting
            for t in args.tracker
        ]
        for r in res["tracking_fusion"]:
            print(
                f"{r['tracker']} (scale {r['tracker_image_scale']}) {r['weighting']} voxel {r['voxel_size'] * 100:.0f} cm: tracking+fusion {r['tracking_fusion_ms']:.1f} ms "
                f"({r['tracking_fusion_fps']:.1f} fps; tracking {r['tracking_ms']:.1f}, fusion {r['fusion_ms']:.1f}) "
                f"| bare Open3D {r['bare_open3d_ms']:.1f} ms ({r['bare_open3d_fps']:.1f} fps) | ratio "
                f"{r['ratio_vs_bare']:.2f} (CPU {r['tracking_fusion_cpu_ms']:.1f} vs {r['bare_open3d_cpu_ms']:.1f} ms: "
                f"{r['cpu_ratio_vs_bare']:.2f}) | ATE {r['ate_cm_aligned']:.2f} cm aligned, "
                f"{r['ate_cm_unaligned']:.2f} cm unaligned | lost {r['tracker_lost']} | first frame "
                f"{r['first_frame_ms']:.0f} ms | load {r['load_start']}-{r['load_end']}",
                flush=True,
            )
    if "intrinsics" not in args.skip:
        res["intrinsics"] = bench_intrinsics(args.data)
        for k, v in res["intrinsics"].items():
            print(f"intrinsics {k}: {v}", flush=True)
    if "gaussians" not in args.skip:
        res["gaussians"] = bench_gaussians(args.data, args.budget, args.images)
        print(f"gaussians: {res['gaussians']}", flush=True)
    res["load_average_end"] = os.getloadavg()[0]
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
