"""Gaussians vs TSDF colour on ../shared/data/icl_livingroom1_micro (211 frames, 640x480, reference poses),
on the bundled synthetic living room (``--scene synthetic``: the ``synthetic`` preset, 240 frames at
320x240) and on the same room with every object checker-textured (``--scene textured``: sharp edges the
3 cm TSDF colour blurs).

Held-out views: every 8th frame (never used for seeding or optimisation). Baseline and Gaussians are
evaluated at the same resolution (``--res``); the TSDF baseline is the raycast colour of the same fused
volume (which, as in the CLI, fuses every frame, held-out ones included: the baseline gets to see them,
the Gaussians do not).

Modes:
  recording  the CLI's pipeline (``cogreal map``, ``eval.schedule='recording'``): no thread; after each
           frame the optimiser takes the view in with ``steps_per_view`` steps, then the preset's
           ``final_optimise_steps`` (``--steps``) steps: the result does not depend on the machine's load
           (``--budget`` adds a wall-clock cap, which does).
  online   the live pipeline's schedule: optimiser thread during ingest (ingest never blocks; frames may be
           dropped), then ``--budget`` seconds (default 120) of extra optimisation. Wall time = ingest +
           budget.
  offline  ceiling diagnosis: ingest without the thread, every supervision frame kept, then optimise for
           ``--budget`` seconds / ``--steps`` steps, evaluating every ``--eval-every`` steps.

Per held-out view the gain (Gaussians over TSDF minus TSDF alone, dB) is reported as min / median / max,
over all pixels and over surface pixels.

Usage:
  .venv/bin/python bench/gaussians.py --res 320x240 --images docs/images
  .venv/bin/python bench/gaussians.py --scene synthetic --res 160x120
  .venv/bin/python bench/gaussians.py --scene textured --res 160x120
  .venv/bin/python bench/gaussians.py --res 320x240 --mode online --budget 120
  .venv/bin/python bench/gaussians.py --res 160x120 --mode offline --steps 3000 --eval-every 500
  --set key=value overrides GaussianConfig fields (JSON values), e.g. --set max_gaussians=40000
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATA = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"


def _load() -> tuple[float, float, float]:
    return os.getloadavg()


def textured_layout(path: Path) -> Path:
    """The bundled living room with every object checker-textured, written to ``path`` (a layout .json)."""
    from mapper.datasets._synthetic import bundled_layout

    lay = bundled_layout()
    objs = [o.model_copy(update={"texture": "checker"}) for o in lay.objects]
    path.write_text(lay.model_copy(update={"name": "livingroom-textured", "objects": objs}).model_dump_json())
    return path


def run(args: argparse.Namespace) -> dict[str, Any]:
    from mapper import load_preset
    from mapper.cli import build, save_comparison

    w, h = (int(v) for v in args.res.split("x"))
    gover: dict[str, Any] = {"render_width": w, "render_height": h}
    for kv in args.set:
        k, v = kv.split("=", 1)
        gover[k] = json.loads(v)
    if args.mode == "offline":
        gover["max_pending"] = 10000
    if args.scene == "icl":
        spec = str(args.data)
        cfg = load_preset(
            "icl",
            {"pose": {"source": "external"}, "fusion": {"voxel_size": args.voxel}, "gaussians": gover},
        )
    else:
        spec = (
            "synthetic"
            if args.scene == "synthetic"
            else str(textured_layout(args.out.with_suffix(".layout.json")))
        )
        cfg = load_preset("synthetic", {"pose": {"source": "external"}, "gaussians": gover})
    ds, m = build(spec, cfg)
    g = m.gaussians
    assert g is not None
    load0 = _load()
    t0 = time.perf_counter()
    if args.mode == "online":
        m.start()
    feed = m.ingest_recorded if args.mode == "recording" else m.ingest
    n = len(ds) if args.frames is None else args.frames
    for i in range(n):
        feed(ds[i])
    m.stop()
    t_ingest = time.perf_counter() - t0
    steps_ingest = g.stats.steps
    curve: list[dict[str, Any]] = []

    def evaluate(label: str) -> dict[str, Any]:
        ev = m.evaluate()
        assert ev is not None
        row = {
            "at": label,
            "steps": g.stats.steps,
            "optimise_s": round(time.perf_counter() - t1, 1),
            "gaussians": len(g.model),
            "psnr": round(ev.psnr, 3),
            "psnr_tsdf": round(ev.psnr_tsdf_baseline, 3),
            "gain_db": round(ev.psnr - ev.psnr_tsdf_baseline, 3),
            "psnr_surface": round(ev.psnr_surface, 3),
            "psnr_tsdf_surface": round(ev.psnr_tsdf_surface, 3),
            "ssim": round(ev.ssim, 4),
            "ssim_tsdf": round(ev.ssim_tsdf_baseline, 4),
            "load": round(_load()[0], 2),
        }
        print(json.dumps(row), flush=True)
        return row

    if args.budget is None:
        args.budget = math.inf if args.mode == "recording" else 120.0
    if args.steps is None and args.mode == "recording":
        args.steps = cfg.eval.final_optimise_steps
    t1 = time.perf_counter()
    g.process_pending()
    t_prepare = time.perf_counter() - t1
    if args.eval_every:
        curve.append(evaluate("start"))
        done = 0
        while (args.steps is None or done < args.steps) and time.perf_counter() - t1 < args.budget:
            chunk = args.eval_every if args.steps is None else min(args.eval_every, args.steps - done)
            left = args.budget - (time.perf_counter() - t1)
            k = g.optimise_for(left, max_steps=chunk)
            done += k
            curve.append(evaluate(f"step {g.stats.steps}"))
            if k < chunk:
                break
    else:
        g.optimise_for(args.budget, max_steps=args.steps)
    t_opt = time.perf_counter() - t1
    t_eval = time.perf_counter()
    ev = m.evaluate(images=3)
    t_eval = time.perf_counter() - t_eval
    assert ev is not None
    if args.images is not None:
        args.images.mkdir(parents=True, exist_ok=True)
        for k, (_index, obs, base, gs) in enumerate(ev.images):
            save_comparison(args.images / f"gaussians_{w}x{h}_{k}.png", obs, base, gs)
    s = g.stats
    return {
        "scene": args.scene,
        "dataset": ds.name,
        "mode": args.mode,
        "eval_resolution": [w, h],
        "voxel_size": args.voxel,
        "frames": n,
        "heldout_views": ev.views,
        "rasterizer": g.rasterizer.name,
        "overrides": {k: v for k, v in gover.items()},
        "gaussian_config": g.config.model_dump(),
        "psnr_tsdf": round(ev.psnr_tsdf_baseline, 3),
        "psnr_gaussians": round(ev.psnr, 3),
        "psnr_gain_db": round(ev.psnr - ev.psnr_tsdf_baseline, 3),
        "psnr_tsdf_surface": round(ev.psnr_tsdf_surface, 3),
        "psnr_gaussians_surface": round(ev.psnr_surface, 3),
        "psnr_gain_surface_db": round(ev.psnr_surface - ev.psnr_tsdf_surface, 3),
        **ev.gain_summary(),
        "psnr_gain_per_view": [round(x, 3) for x in ev.gains],
        "pruned_harmful": s.pruned_harmful,
        "ssim_tsdf": round(ev.ssim_tsdf_baseline, 4),
        "ssim_gaussians": round(ev.ssim, 4),
        "gaussians": len(g.model),
        "steps_during_ingest": steps_ingest,
        "steps_total": s.steps,
        "seeded": s.seeded,
        "pruned": s.pruned,
        "densified": s.densified,
        "views": s.views,
        "dropped_frames": s.dropped_frames,
        "ingest_s": round(t_ingest, 1),
        "of_which_take_in_s": round(m.timings.gaussians_s, 1),
        "optimise_s": round(t_opt, 1),
        "of_which_prepare_s": round(t_prepare, 1),
        "wall_s": round(t_ingest + t_opt, 1),
        "eval_s": round(t_eval, 1),
        "load_average_start": [round(v, 2) for v in load0],
        "load_average_end": [round(v, 2) for v in _load()],
        "cpus": os.cpu_count(),
        "curve": curve,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", choices=["icl", "synthetic", "textured"], default="icl")
    ap.add_argument("--data", type=Path, default=DATA, help="the ICL scene's folder")
    ap.add_argument("--res", default="320x240", help="evaluation = render resolution, WxH")
    ap.add_argument("--mode", choices=["recording", "online", "offline"], default="recording")
    ap.add_argument(
        "--budget", type=float, default=None, help="optimisation seconds after ingest (online: 120)"
    )
    ap.add_argument(
        "--steps", type=int, default=None, help="stop after this many steps (recording: the preset's)"
    )
    ap.add_argument("--eval-every", type=int, default=0, help="steps between evaluations (curve)")
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--voxel", type=float, default=0.02)
    ap.add_argument("--set", nargs="*", default=[], help="GaussianConfig overrides key=json")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_gaussians.json")
    ap.add_argument("--images", type=Path, default=None)
    args = ap.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.scene == "icl" and not args.data.is_dir():
        print(f"skip: {args.data} is absent (see ../shared/data/README.md)")
        return 0
    res = run(args)
    print(json.dumps({k: v for k, v in res.items() if k != "curve"}), flush=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
