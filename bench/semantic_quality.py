"""The semantic half of ``cogreal map synthetic --preset synthetic --semantics``, without the Gaussians:
TSDF fusion on the dataset's poses with the semantic layer beside it (ground-truth masks, segmentations
integrated in line), then the per-object table, coverage, centroids, mIoU and the agreement of the
published per-object PSNR with an offline evaluation on the held-out views.

    .venv/bin/python bench/semantic_quality.py [--preset synthetic] [--frames 240] [--rate 2]
        [--layout eval_corpus/scenes/office/layout.json --size 160x120] [--out out/bench_semantic_quality.json]

Per object (label#layout id): coverage, centroid errors, segmented views and pixels, Label Splats; the
published ``quality.psnr_db`` (what ``quality_report`` serves, read after the run) beside the offline
PSNR (the finished map's raycast colour inside the object's ground-truth mask, pooled over every 8th
frame) and Spearman's rho across objects (target >= 0.8). ``--reobserve`` also measures the published
PSNR of every object after the first half of the orbit and after the whole orbit (re-observation).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from mapper._config import load_preset  # noqa: E402
from mapper._fusion import TSDFFusion  # noqa: E402
from mapper.datasets import open_dataset  # noqa: E402
from mapper.semantics import (  # noqa: E402
    FusionHooks,
    GroundTruthSegmenter,
    LabelSplatConfig,
    SemanticMapper,
    SemanticsConfig,
)
from mapper.semantics._evaluate import format_table, quality_agreement, score_semantics  # noqa: E402


def run(a: argparse.Namespace) -> dict[str, Any]:
    cfg = load_preset(a.preset)
    d = cfg.dataset
    size = tuple(int(v) for v in a.size.split("x")) if a.size else (d.synthetic_width, d.synthetic_height)
    ds: Any = open_dataset(
        str(a.layout) if a.layout else "synthetic",
        kind="synthetic",
        intrinsics=cfg.camera.intrinsics,
        synthetic_frames=a.frames or d.synthetic_frames,
        synthetic_size=size,
        synthetic_noise=d.synthetic_noise,
    )
    fcfg = cfg.fusion.model_copy(update={"raycast_weight_threshold": 0.01})
    fusion = TSDFFusion(fcfg)
    sc = SemanticsConfig(rate_hz=a.rate, label_splats=LabelSplatConfig(splat_voxel=a.splat_voxel))
    sem = SemanticMapper(GroundTruthSegmenter(ds.layout), sc, hooks=FusionHooks(fusion))
    t0 = time.perf_counter()
    half: dict[int, float] = {}
    try:
        n = len(ds)
        for i, f in enumerate(ds):
            sem.add(f, process=False)
            fusion.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
            sem.process_ready()
            if a.reobserve and i == n // 2 - 1:
                sem.refresh_quality()
                half = {o.id: o.quality.psnr_db for o in sem.objects() if o.quality.psnr_db is not None}
        sem.finish()
        ingest_s = time.perf_counter() - t0
        surface, _ = fusion.surface_points()
        scores = score_semantics(ds.layout, sem, surface, None, None)

        def render(fr: Any) -> Any:
            r = fusion.raycast(fr.intrinsics, fr.T_world_cam)
            return np.round(np.clip(r.color, 0, 1) * 255).astype(np.uint8)

        qa = quality_agreement(ds, sem, render)
        # surface completion's precision: completed points within 4 cm of their own object's true surface
        from mapper.semantics._evaluate import gt_surface_points

        gt, _, gt_ids = gt_surface_points(ds.layout, 0.02)
        right = 0
        labels = {o.id: o.label for o in sem.objects()}
        cids = [sem.instances.resolve(int(i)) for i in sem.completed_ids]
        for k, p in enumerate(sem.completed_points):
            lab = labels.get(cids[k])
            near = [g for g in ds.layout.objects if g.label == lab]
            for g in near:
                q = gt[gt_ids == g.id]
                if len(q) and float(np.min(np.linalg.norm(q - p, axis=1))) <= 0.04:
                    right += 1
                    break
        full = {o.id: o.quality.psnr_db for o in sem.objects() if o.quality.psnr_db is not None}
    finally:
        sem.close()
    rows = scores["per_object"]
    out: dict[str, Any] = {
        "semantic_coverage": round(scores["semantic_coverage"], 2),
        "centroid_error_cm": round(scores["centroid_error_cm"], 2),
        "centroid_error_cm_observed": round(scores["centroid_error_cm_observed"], 2),
        "semantic_miou": round(scores["semantic_miou"], 2),
        "quality_rank_correlation": qa.rank_correlation,
        "quality_objects": qa.objects,
        "quality_published_psnr": qa.published_psnr,
        "quality_offline_psnr": qa.offline_psnr,
        "quality_offline_views": qa.offline_views,
        "label_splats": len(sem.splats),
        "completed_points": int(sem.completed_points.shape[0]),
        "completed_on_own_class_surface": round(right / max(1, int(sem.completed_points.shape[0])), 4),
        "objects": len(sem.objects()),
        "segmentations": sem.segmentations,
        "quality_renders": sem.quality.renders,
        "per_object": [r.model_dump() for r in rows],
        "frames": len(ds),
        "run_s": round(ingest_s, 1),
    }
    if a.reobserve:
        both = sorted(set(half) & set(full))
        gains = [full[k] - half[k] for k in both]
        out["reobserve"] = {
            "objects": len(both),
            "psnr_half": {str(k): round(half[k], 2) for k in both},
            "psnr_full": {str(k): round(full[k], 2) for k in both},
            "gain_db_median": float(np.median(gains)) if gains else None,
            "rose": int(sum(g > 0 for g in gains)),
        }
    out["table"] = format_table(rows)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="synthetic")
    ap.add_argument("--frames", type=int, default=0, help="0 = the preset's")
    ap.add_argument(
        "--layout", type=Path, default=None, help="a scene's layout.json (default: the bundled room)"
    )
    ap.add_argument("--size", default=None, help="WxH of the synthetic frames (default: the preset's)")
    ap.add_argument("--rate", type=float, default=2.0)
    ap.add_argument("--splat-voxel", type=float, default=0.02)
    ap.add_argument("--reobserve", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_semantic_quality.json")
    a = ap.parse_args()
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    row = run(a)
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    row["config"] = {
        "preset": a.preset,
        "layout": None if a.layout is None else f"{a.layout.parent.name}/{a.layout.name}",
        "size": a.size,
        "frames": row["frames"],
        "rate_hz": a.rate,
        "splat_voxel": a.splat_voxel,
    }
    row["load_avg_start"] = [round(x, 2) for x in load0]
    row["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    print(row["table"])
    for k, v in row.items():
        if k not in ("table", "per_object", "quality_published_psnr", "quality_offline_psnr"):
            print(f"{k:28s} {v}")
    print("published vs offline PSNR (dB):")
    for k in row["quality_published_psnr"]:
        print(f"  {k:16s} {row['quality_published_psnr'][k]:6.2f} {row['quality_offline_psnr'][k]:6.2f}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(row, indent=2) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
