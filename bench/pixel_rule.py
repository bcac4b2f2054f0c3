"""Which pixel a voxel takes when a depth frame is fused (``FusionConfig.pixel_rule``): the nearest pixel
centre (the default since 2026-12-25) against Open3D's floor rule (half a pixel off), on held-out views.

    python bench/pixel_rule.py [--voxel 0.01 0.02] [--out out/pixel_rule.json]

On the recorded sequences in ``../shared/data`` (``icl_livingroom1_micro``, ICL-NUIM's 481.2 / 480
intrinsics, and ``redwood_rgbd_5``; each skipped with a message when absent) with their reference poses:
every frame but each 8th is fused with the noise-weighted compiled kernel under each rule; each 8th frame
(offset 4) is held out and never fused. Per rule: the held-out views' TSDF colour PSNR over the pixels
where both the map and the sensor have depth, the median absolute depth residual, and the share of pixels
with sensor depth that the map renders (coverage). Both rules see the same frames in the same order.

A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mapper import FusionConfig, TSDFFusion, psnr  # noqa: E402
from mapper.datasets import Intrinsics, RedwoodDataset  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
ICL = Intrinsics(width=640, height=480, fx=481.2, fy=480.0, cx=319.5, cy=239.5)
HOLD, OFFSET = 8, 4


def _sequence(name: str) -> RedwoodDataset | None:
    root = DATA / name
    if not root.is_dir():
        print(f"{name}: not in {DATA}, skipped", file=sys.stderr)
        return None
    return RedwoodDataset(root, intrinsics=ICL) if name.startswith("icl") else RedwoodDataset(root)


def _run(ds: RedwoodDataset, voxel: float, rule: str) -> dict[str, Any]:
    fu = TSDFFusion(FusionConfig(voxel_size=voxel, device="CPU:0", pixel_rule=rule))  # type: ignore[arg-type]
    t0 = time.perf_counter()
    fused = 0
    for i in range(len(ds)):
        if i % HOLD == OFFSET:
            continue
        f = ds[i]
        if f.T_world_cam is None:
            continue
        fu.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        fused += 1
    fuse_s = time.perf_counter() - t0
    ps, de, cov = [], [], []
    for i in range(OFFSET, len(ds), HOLD):
        f = ds[i]
        if f.T_world_cam is None:
            continue
        r = fu.raycast(f.intrinsics, f.T_world_cam)
        seen = f.depth > 0
        m = (r.depth > 0) & seen
        ps.append(psnr(r.color, f.color / 255.0, m))
        de.append(float(np.median(np.abs(r.depth[m] - f.depth[m]))))
        cov.append(float(m.sum() / max(int(seen.sum()), 1)))
    return {
        "frames_fused": fused,
        "views_held_out": len(ps),
        "psnr_db_mean": round(statistics.mean(ps), 3),
        "psnr_db_per_view": [round(p, 3) for p in ps],
        "depth_residual_mm_median": round(1000 * statistics.median(de), 3),
        "coverage_mean": round(statistics.mean(cov), 4),
        "fuse_ms_per_frame": round(1000 * fuse_s / max(fused, 1), 2),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--voxel", type=float, nargs="+", default=[0.01, 0.02])
    ap.add_argument("--sequences", nargs="+", default=["icl_livingroom1_micro", "redwood_rgbd_5"])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "pixel_rule.json")
    a = ap.parse_args()
    res: dict[str, Any] = {"load_start": os.getloadavg(), "runs": []}
    for name in a.sequences:
        ds = _sequence(name)
        if ds is None:
            continue
        for voxel in a.voxel:
            row: dict[str, Any] = {"sequence": name, "frames": len(ds), "voxel_m": voxel}
            for rule in ("nearest", "floor"):
                row[rule] = _run(ds, voxel, rule)
            pn, pf = row["nearest"]["psnr_db_per_view"], row["floor"]["psnr_db_per_view"]
            row["psnr_gain_db_mean"] = round(statistics.mean(x - y for x, y in zip(pn, pf, strict=True)), 3)
            row["views_better"] = sum(x > y for x, y in zip(pn, pf, strict=True))
            res["runs"].append(row)
            print(json.dumps({k: v for k, v in row.items() if k not in ("nearest", "floor")}
                             | {r: {k: v for k, v in row[r].items() if k != "psnr_db_per_view"}
                                for r in ("nearest", "floor")}))  # fmt: skip
    res["load_end"] = os.getloadavg()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
