"""How long the remote-stereo eye's stages run uninterrupted: with the ingest beacon each stage first waits
while the mapper is inside a frame, and a stage that has begun runs to its end, beside the mapper's next
frame if one arrives meanwhile. So the longest stage bounds how much of a frame the eyes can overlap.

    python bench/rsis_stages.py [--frames 90,240] [--eye 256] [--views 30] [--mesh-cells 0.03,0.04]
        [--out out/rsis_stages.json]

For each map size: ``run_live_mapping`` of the bundled room (as ``cogreal demo`` maps it, flat out) into a
fresh SQLite store, then ``StereoRenderer`` renders ``--views`` eyes orbiting the room with a probe in place
of the beacon link (never lit: it only stamps the time at each stage boundary). Prints and writes, per map:
its Gaussians and mesh triangles, the eye's time (median), and the stage lengths (median per stage, the
longest overall), the first 5 views left out (loads, compilation). With ``--mesh-cells`` the same views
again for each level of detail (``StereoSettings.mesh_cell_m``): the same numbers, and the eyes' PSNR
against the full mesh's (decoded JPEGs of the same views; the full mesh's own row is its JPEG against
itself, so inf).
"""

from __future__ import annotations

import argparse
import io
import itertools
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "bench"))

import numpy as np  # noqa: E402


class StageProbe:
    """Stands in for ``BeaconLink``: never lit, it notes when each stage begins."""

    def __init__(self) -> None:
        self.stamps: list[float] = []

    def wait_dark(self) -> float:
        self.stamps.append(time.perf_counter())
        return 0.0

    def close(self) -> None:
        pass


def _eye(centre: tuple[float, float, float], a: float) -> object:
    from server.streaming._stereo import EyePose

    eye = np.array([centre[0] + math.cos(a), centre[1] + math.sin(a), 1.2])
    fwd = np.array([centre[0], centre[1], 1.0]) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    M = np.eye(4)  # the GL camera (x right, y up, -z forward) -> map
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = right, np.cross(right, fwd), -fwd, eye
    return EyePose(matrix=M.T.reshape(-1).tolist(), fov_y_deg=90)


def _views(
    store: object, data: object, eye: int, views: int, cell: float | None
) -> tuple[dict[str, object], list[np.ndarray]]:
    from PIL import Image

    from server.streaming._stereo import StereoRenderer

    probe = StageProbe()
    r = StereoRenderer(store, "default", eye, eye, beacon=probe, mesh_cell_m=cell)  # type: ignore[arg-type]
    totals: list[float] = []
    stages: list[list[float]] = []
    images: list[np.ndarray] = []
    try:
        for i in range(views):
            probe.stamps.clear()
            t0 = time.perf_counter()
            jpeg, _ = r.render(_eye(data.layout.room.center, 2 * math.pi * i / views))  # type: ignore[attr-defined]
            t1 = time.perf_counter()
            if i >= 5:
                totals.append((t1 - t0) * 1000)
                seq = [t0, *probe.stamps, t1]
                stages.append([(b - a) * 1000 for a, b in itertools.pairwise(seq)])
                images.append(np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"), np.float64))
        n_g = r._display.n if r._display is not None else 0
        n_t = len(r._mesh.triangles) if r._mesh is not None else 0
    finally:
        r.close()
    same = len({len(s) for s in stages}) == 1
    row: dict[str, object] = {
        "mesh_cell_m": cell,
        "gaussians": n_g,
        "mesh_triangles": n_t,
        "eye_ms_p50": round(statistics.median(totals), 2),
        "stages": len(stages[0]) if same else None,
        "stage_ms_p50": [round(statistics.median(x), 2) for x in zip(*stages, strict=True)] if same else None,
        "stage_ms_max": round(max(max(s) for s in stages), 2),
        "longest_stage_ms_p50": round(statistics.median(max(s) for s in stages), 2),
    }
    return row, images


def _psnr(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    mse = float(np.mean([np.mean((x - y) ** 2) for x, y in zip(a, b, strict=True)]))
    return math.inf if mse == 0 else round(10 * math.log10(255.0**2 / mse), 2)


def measure(frames: int, eye: int, views: int, cells: list[float]) -> dict[str, object]:
    from _stream_ingest import Prerendered

    from mapper.semantics import LiveConfig, run_live_mapping
    from scene_model import open_store

    data = Prerendered(frames)
    with tempfile.TemporaryDirectory() as d:
        db = f"sqlite:///{Path(d) / 'map.db'}"
        open_store(db).close()
        run_live_mapping(data, db, config=LiveConfig(pace=None))
        store = open_store(db)
        try:
            full, ref = _views(store, data, eye, views, None)
            lods = []
            for c in cells:
                row, imgs = _views(store, data, eye, views, c)
                row["psnr_vs_full_db"] = _psnr(imgs, ref)
                lods.append(row)
        finally:
            store.close()
    return {"frames": frames, **full, "lods": lods}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--frames", default="90,240", help="map sizes: frames of the bundled room, comma-separated"
    )
    ap.add_argument("--eye", type=int, default=256, help="pixels per side of an eye")
    ap.add_argument("--views", type=int, default=30)
    ap.add_argument(
        "--mesh-cells", default="", help="levels of detail of the mesh to compare, metres, comma-separated"
    )
    ap.add_argument("--out", default="out/rsis_stages.json")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    rows = []
    for f in (int(x) for x in args.frames.split(",")):
        cells = [float(x) for x in args.mesh_cells.split(",") if x]
        row = measure(f, args.eye, args.views, cells)
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = {
        "maps": rows,
        "eye": args.eye,
        "load_avg_1m": [load0, os.getloadavg()[0]],
        "cpu_count": os.cpu_count(),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
