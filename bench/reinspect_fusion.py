"""Deterministic offline twin of ``bench/robot_loop.py``'s re-observation missions, for comparing TSDF
fusion rules without the live loop's timing noise (thread timing, dropped frames, load: ±1 object rose and
±0.3 dB of median gain between identical live runs).

    python bench/reinspect_fusion.py [--far 80] [--objects 20] [--seed 0] [--ids 36,16,...] [--voxel 0.02]
        [--max-weight W] [--trunc VOXELS] [--pixel-rule nearest|floor] [--standoff 0.9] [--width 160]
        [--out out/reinspect_fusion.json]

On the synthetic living room (``eval_corpus/scenes/living_room``), with the robot camera
(``tools.robots._camera.RobotCamera``, 160x120): ``--far`` frames at random free floor poses and headings
(``--seed``) are fused into a ``TSDFFusion``; each layout object's quality is the pooled PSNR of the map's
raycast over its ground-truth mask pixels in up to 8 of those views (spread over the sequence; masks of 20
pixels or more, ``QualityTracker``'s minimum). ``--far / 4`` more frames are rendered and never fused: the
held-out quality (``quality_heldout_db_*``, per object, before any mission), a novel-view check on the
map itself. The ``--objects`` lowest-quality objects (or ``--ids``, layout ids, in that order: the same
objects across variants) are then re-observed one after the other, as reinspect missions would be: the up
to 3 views ``tools._viewpoints.viewpoints`` plans at the mission's standoff (``--standoff``, 0.9 m) are rendered
and fused. ``--width`` sets the robot camera's and the viewpoint planner's image width (height 3/4 of it).
Per object: the old views' PSNR before / after (``old_gain_db``), the new views' PSNR by the map before the
mission (its baseline) / after (``new_gain_db``), and both pooled (``gain_db``: the reinspect report's
same-views rule; ``rose`` counts ``gain_db > 0``).

A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mapper import FusionConfig, TSDFFusion  # noqa: E402
from scene_model import SceneLayout, SceneModel  # noqa: E402
from tools import ToolConfig  # noqa: E402
from tools._config import CameraSpec, ViewpointConfig  # noqa: E402
from tools._context import SceneView  # noqa: E402
from tools._errors import NoFreeGoalError, NoPathError  # noqa: E402
from tools._safety import blocking_object, obstacles  # noqa: E402
from tools._viewpoints import viewpoints  # noqa: E402
from tools.robots._camera import CameraConfig, RobotCamera  # noqa: E402

WINDOW, MIN_PIXELS, VIEWS = 8, 20, 3


def _sse(fu: TSDFFusion, cam: RobotCamera, T: np.ndarray, color: np.ndarray, mask: np.ndarray) -> float:
    r = fu.raycast(cam.K, T)
    rend = np.round(r.color * 255.0).astype(np.uint8)
    a = rend[mask].astype(np.float64) / 255.0
    b = color[mask].astype(np.float64) / 255.0
    return float(((a - b) ** 2).sum())


def _psnr(sse: float, px: int) -> float:
    return 10 * math.log10(3 * px / max(sse, 1e-12))


def run(a: argparse.Namespace) -> dict[str, Any]:
    t0 = time.perf_counter()
    corpus = ROOT / "eval_corpus" / "scenes" / "living_room"
    layout = SceneLayout.model_validate_json((corpus / "layout.json").read_text())
    lines = (corpus / "versions.jsonl").read_text().splitlines()
    last = SceneModel.model_validate_json([x for x in lines if x.strip()][-1])
    gt_of = {int(k): v for k, v in json.loads((corpus / "meta.json").read_text())["gt_of"].items()}
    cam = RobotCamera(layout, CameraConfig(width=a.width, height=a.width * 3 // 4))
    spec = CameraSpec(width=a.width, height=a.width * 3 // 4)
    tc = ToolConfig(scene_id=last.scene_id, viewpoints=ViewpointConfig(camera=spec))
    view = SceneView(last)
    obs = obstacles(view.scene, tc.safety)
    bb = last.bounds.aabb
    rad = tc.safety.robot_radius_m
    cfg: dict[str, Any] = {"voxel_size": a.voxel, "device": "CPU:0"}
    if a.max_weight is not None:
        cfg["max_weight"] = a.max_weight
    if a.trunc is not None:
        cfg["trunc_voxels"] = a.trunc
    if a.pixel_rule is not None:
        cfg["pixel_rule"] = a.pixel_rule
    fu = TSDFFusion(FusionConfig(**cfg))
    rng = random.Random(a.seed)
    views: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}  # layout id -> (T, colour, mask)
    n = 0
    while n < a.far:
        x = rng.uniform(bb.min[0] + rad, bb.max[0] - rad)
        y = rng.uniform(bb.min[1] + rad, bb.max[1] - rad)
        if blocking_object(x, y, obs, rad) is not None:
            continue
        color, depth, inst, T = cam.render(x, y, rng.uniform(-math.pi, math.pi))
        fu.integrate(depth, color, cam.K, T)
        n += 1
        for lid in np.unique(inst):
            m = inst == lid
            if lid > 0 and m.sum() >= MIN_PIXELS:
                views.setdefault(int(lid) - 1, []).append((T, color, m))
    held: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}  # views not fused
    n = 0
    while n < a.far // 4:
        x = rng.uniform(bb.min[0] + rad, bb.max[0] - rad)
        y = rng.uniform(bb.min[1] + rad, bb.max[1] - rad)
        if blocking_object(x, y, obs, rad) is not None:
            continue
        color, depth, inst, T = cam.render(x, y, rng.uniform(-math.pi, math.pi))
        n += 1
        for lid in np.unique(inst):
            m = inst == lid
            if lid > 0 and m.sum() >= MIN_PIXELS:
                held.setdefault(int(lid) - 1, []).append((T, color, m))
    for lid, vs in views.items():  # the window: up to 8 spread over the sequence
        if len(vs) > WINDOW:
            views[lid] = [vs[round(i * (len(vs) - 1) / (WINDOW - 1))] for i in range(WINDOW)]

    def quality(lid: int, vs: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[float, int]:
        s, p = 0.0, 0
        for T, c, m in vs:
            s += _sse(fu, cam, T, c, m)
            p += int(m.sum())
        return s, p

    scene_of = {v: k for k, v in sorted(gt_of.items(), reverse=True) if v is not None}
    q0 = {lid: _psnr(*quality(lid, vs)) for lid, vs in views.items() if lid in scene_of}
    qh = {lid: _psnr(*quality(lid, vs)) for lid, vs in held.items()}
    order = sorted(q0, key=lambda k: q0[k])
    if a.ids:
        order = [int(x) for x in a.ids.split(",")]
    rows: list[dict[str, Any]] = []
    for lid in order:
        if len(rows) >= a.objects:
            break
        target = view.scene.object(scene_of[lid]) if hasattr(view.scene, "object") else None
        if target is None:
            target = next((o for o in view.scene.active_objects if o.id == scene_of[lid]), None)
        if target is None:
            continue
        try:
            vps = viewpoints(target, a.standoff, view, tc, None, count=VIEWS)
        except (NoFreeGoalError, NoPathError) as exc:  # no viewpoint: not a mission
            print(f"object {lid}: {type(exc).__name__}", file=sys.stderr)
            continue
        new = []
        for vp in vps:
            color, depth, inst, T = cam.render(vp.pose.x, vp.pose.y, vp.pose.yaw)
            m = inst == lid + 1
            new.append((T, color, depth, m))
        new_scored = [(T, c, m) for T, c, _d, m in new if m.sum() >= MIN_PIXELS]
        old_b = quality(lid, views[lid])
        new_b = quality(lid, new_scored)
        for T, c, d, _m in new:
            fu.integrate(d, c, cam.K, T)
        old_a = quality(lid, views[lid])
        new_a = quality(lid, new_scored)
        both_b = _psnr(old_b[0] + new_b[0], old_b[1] + new_b[1])
        both_a = _psnr(old_a[0] + new_a[0], old_a[1] + new_a[1])
        row = {
            "layout_id": lid,
            "label": target.label,
            "old_views": len(views[lid]),
            "new_views": len(new_scored),
            "old_gain_db": round(_psnr(*old_a) - _psnr(*old_b), 3),
            "new_gain_db": round(_psnr(*new_a) - _psnr(*new_b), 3) if new_scored else None,
            "before_db": round(both_b, 3),
            "gain_db": round(both_a - both_b, 3),
        }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    gains = [float(r["gain_db"]) for r in rows]
    newg = [float(r["new_gain_db"]) for r in rows if r["new_gain_db"] is not None]
    return {
        "config": cfg,
        "far": a.far,
        "camera_px": [cam.K.width, cam.K.height],
        "seed": a.seed,
        "objects": len(rows),
        "rose": sum(g > 0 for g in gains),
        "gain_db_median": round(statistics.median(gains), 3),
        "gain_db_mean": round(statistics.mean(gains), 3),
        "old_rose": sum(float(r["old_gain_db"]) > 0 for r in rows),
        "old_gain_db_median": round(statistics.median(float(r["old_gain_db"]) for r in rows), 3),
        "new_gain_db_median": round(statistics.median(newg), 3) if newg else None,
        "quality_far_db_median": round(statistics.median(q0.values()), 3),
        "quality_heldout_db_median": round(statistics.median(qh.values()), 3),
        "quality_heldout_db_mean": round(statistics.mean(qh.values()), 3),
        "heldout_objects": len(qh),
        "wall_s": round(time.perf_counter() - t0, 1),
        "rows": rows,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--far", type=int, default=80)
    ap.add_argument("--objects", type=int, default=20)
    ap.add_argument("--voxel", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=160, help="robot camera width, px (height 3/4 of it)")
    ap.add_argument("--max-weight", type=float, default=None, help="FusionConfig.max_weight")
    ap.add_argument("--trunc", type=float, default=None, help="FusionConfig.trunc_voxels")
    ap.add_argument(
        "--pixel-rule", choices=["nearest", "floor"], default=None, help="FusionConfig.pixel_rule"
    )
    ap.add_argument("--standoff", type=float, default=0.9, help="the missions' standoff, metres")
    ap.add_argument(
        "--ids", default="", help="the layout ids to re-observe, in order (default: lowest quality)"
    )
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    res = run(a)
    text = json.dumps(res, indent=1)
    print(json.dumps({k: v for k, v in res.items() if k != "rows"}))
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
