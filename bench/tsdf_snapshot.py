"""What a reinspect baseline costs: ``TSDFFusion.snapshot()`` on the living room.

    python bench/tsdf_snapshot.py [--frames 240] [--voxel 0.04] [--size 160x120] [--out FILE]

Fuses ``--frames`` frames of an orbit of the synthetic living room (``eval_corpus/scenes/living_room``
layout, the robot camera's 160 x 120 by default, noise-weighted compiled fusion at the robot loop's 4 cm
voxels), then takes 5 snapshots and reports the map's active blocks, a snapshot's bytes, its copy time
(under the map's lock: what the ingest thread waits), and one raycast of the robot camera's frame by the
snapshot and by the live map (whole rays, as the prediction renders), checking that the two are equal.
Also after a quarter of the frames (a map early in a run). A benchmark, not a test.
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

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from mapper import FusionConfig, TSDFFusion  # noqa: E402
from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset  # noqa: E402


def _measure(fus: TSDFFusion, K: Intrinsics, T: np.ndarray) -> dict[str, Any]:
    copies, sizes = [], []
    snap = fus.snapshot()
    for _ in range(5):
        t0 = time.perf_counter()
        snap = fus.snapshot()
        copies.append(time.perf_counter() - t0)
        sizes.append(snap.nbytes)
    t0 = time.perf_counter()
    live = fus.raycast(K, T)
    t_live = time.perf_counter() - t0
    t0 = time.perf_counter()
    frozen = snap.raycast(K, T)
    t_snap = time.perf_counter() - t0
    return {
        "frames": fus.frames,
        "active_blocks": fus.active_blocks(),
        "snapshot_mb": round(sizes[-1] / 2**20, 2),
        "copy_ms_median": round(1000 * statistics.median(copies), 2),
        "copy_ms_max": round(1000 * max(copies), 2),
        "raycast_ms_live": round(1000 * t_live, 2),
        "raycast_ms_snapshot": round(1000 * t_snap, 2),
        "equal": bool(np.array_equal(live.color, frozen.color) and np.array_equal(live.depth, frozen.depth)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--voxel", type=float, default=0.04)
    ap.add_argument("--size", default="160x120")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(w, h)
    layout = ROOT / "eval_corpus" / "scenes" / "living_room" / "layout.json"
    ds = SyntheticDataset(str(layout), intrinsics=K, trajectory=OrbitTrajectory(frames=a.frames))
    fus = TSDFFusion(FusionConfig(voxel_size=a.voxel, raycast_weight_threshold=0.01))
    load0 = os.getloadavg()
    rows = []
    for i in range(len(ds)):
        f = ds[i]
        assert f.T_world_cam is not None
        fus.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        if i + 1 in (len(ds) // 4, len(ds)):
            rows.append(_measure(fus, K, f.T_world_cam))
    out = {
        "scene": "living_room",
        "size": [w, h],
        "voxel_m": a.voxel,
        "runs": rows,
        "load_start": [round(x, 2) for x in load0],
        "load": [round(x, 2) for x in os.getloadavg()],
        "time_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
