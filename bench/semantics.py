"""Semantic mapping benchmark on the bundled synthetic living room (ground truth from its layout).

    .venv/bin/python bench/semantics.py [--size 160x120] [--frames 240] [--fps 10] [--rate 2]
        [--fps-repeats 10] [--fps-pace 2] [--fps-only] [--out out/bench_semantics.json]

Prints a table and writes JSON: mIoU/mAcc/f-mIoU/f-Acc (k=5 label transfer to the ground-truth
surface), semantic coverage with and without Label Splats, centroid errors (box centre vs the layout
box centre; vs the same estimator on the observed ground-truth surface; per object), held-out PSNR with
and without the semantic layer, and the mapper's ingest fps with semantics at the given rate (wall
clock, own threads) and without: ``--fps-repeats`` alternating pairs of passes paced at ``--fps-pace`` times
the dataset clock (2: a 20 fps stream, the paper's 20 fps / 2 Hz setting; 0: as fast as possible) after one
unrecorded warm-up pass, every pass and the load average recorded, with the paired ratio's bootstrap 95%
interval, late frames and the sustained rate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset  # noqa: E402
from mapper.semantics import GroundTruthSegmenter, LabelSplatConfig, SemanticsConfig  # noqa: E402
from mapper.semantics._evaluate import evaluate_semantics  # noqa: E402
from mapper.semantics._ingest_fps import measure_ingest_fps  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="160x120")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=2.0)
    ap.add_argument("--splat-voxel", type=float, default=0.02)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--fps-repeats", type=int, default=10)
    ap.add_argument(
        "--fps-pace", type=float, default=2.0, help="x the dataset clock; 0 = as fast as possible"
    )
    ap.add_argument("--fps-only", action="store_true", help="only the ingest frame rate with / without")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_semantics.json")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(w, h)
    ds = SyntheticDataset(intrinsics=K, trajectory=OrbitTrajectory(frames=a.frames, fps=a.fps))
    cfg = SemanticsConfig(rate_hz=a.rate, label_splats=LabelSplatConfig(splat_voxel=a.splat_voxel))
    load0 = os.getloadavg()
    row: dict[str, Any]
    if a.fps_only:  # the frame-rate half alone (measure_ingest_fps), without the quality pipeline
        speed = measure_ingest_fps(
            ds, GroundTruthSegmenter(ds.layout), cfg, repeats=a.fps_repeats, pace=a.fps_pace or None
        )
        row = speed.model_dump()
    else:
        m = evaluate_semantics(
            ds,
            GroundTruthSegmenter(ds.layout),
            cfg,
            gaussian_steps=a.steps,
            fps_repeats=a.fps_repeats,
            fps_pace=a.fps_pace or None,
        )
        row = m.model_dump()
    row["config"] = {
        "size": a.size,
        "frames": a.frames,
        "fps": a.fps,
        "rate_hz": a.rate,
        "splat_voxel": a.splat_voxel,
        "gaussian_steps": a.steps,
        "fps_repeats": a.fps_repeats,
        "fps_pace": a.fps_pace or None,
    }
    row["load_avg_start"] = [round(x, 2) for x in load0]
    row["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    for k, v in row.items():
        if k not in ("per_class_iou", "config", "centroid_errors_cm", "passes"):
            print(f"{k:36s} {v:.2f}" if isinstance(v, float) else f"{k:36s} {v}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(row, indent=2) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
