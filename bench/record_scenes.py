"""Re-record evaluation scenes from the mapper's real output.

For each named scene, the mapper maps the scene's ground-truth layout with its synthetic RGB-D renderer
(``mapper.semantics.run_live_mapping``: TSDF fusion on the renderer's poses, the ground-truth segmenter,
instances, Label Splats, per-object quality) and publishes Scene Model versions into a fresh SQLite
store; the published versions are then exported to ``<out>/<scene>_mapped/`` as an evaluation scene
(``layout.json`` copied, ``versions.jsonl`` = the store's versions, ``meta.json`` with
``"source": "mapper"`` and no ``gt_of``, so the corpus associates online ids by box IoU).

```
.venv/bin/python bench/record_scenes.py                         # living_room and office into out/scenes
.venv/bin/python bench/record_scenes.py --scenes lab --size 160x120 --frames 90
.venv/bin/python bench/record_scenes.py --out eval_corpus/scenes --json bench/record_scenes.json
python -m eval_corpus                                           # then regenerate the cases
```

By default nothing tracked changes: the scenes go to ``out/scenes/<scene>_mapped/`` and the table's
rows to ``out/bench_record_scenes.json``; the third line replaces the committed scenes (and their
recorded rows), which the corpus generator reads. Prints a table and writes the JSON. Segmentation is synchronous on the dataset
clock and versions are cut on the dataset clock, so a rerun publishes the same versions with the same
object ids, labels, statuses and merges (checked for living_room: identical), but the mapper's threaded
fusion moves centroids and boxes by up to ~2 mm and ``mapper.fps`` is wall-clock; that is why the
exported versions are committed and the corpus generator reads them rather than re-running the mapper.

``--scenes icl_livingroom`` records the real ICL-NUIM living room (``--icl``, default
``../shared/data/icl_livingroom1_micro``, 211 frames, 640x480) with the *learned* segmenter
(``mapper.semantics.LearnedSegmenter``: the CenterNet COCO detector + depth masks; its weights come from
``python -m mapper.semantics.fetch_models``) into ``icl_livingroom_mapped/``. Two things have no source in
the data and are fixed here, by hand, once:

- ``ICL_ALIGN``: the dataset's world frame (the Open3D trajectory's, y down) turned gravity-aligned
  (z up, floor at z = 0, x along the back wall, camera 0 above the origin): the floor plane fitted by
  RANSAC to the back-projected depth of every 15th frame (59k inliers within 1.5 cm, normal 1.7 deg from
  camera 0's image-down axis), the back wall's normal by RANSAC on the points above the floor.
- ``ICL_LAYOUT``: the ground-truth layout, hand-annotated in that frame: four objects (the armchair, the
  low wooden cabinet, the vase on it, the wall TV), boxes from the observed surface (points selected by
  position and colour: dark brown for the cabinet, dark/saturated at the wall for the TV, light above the
  cabinet for the vase, the connected cluster in front of the wall for the chair), checked by drawing
  them into frames 0-175. The curtains and the window are not objects here. Only what the camera saw is
  boxed: the TV and the cabinet continue beyond the images.

The aligned poses come from the mapper's own ``mapper.datasets.AlignedDataset`` with ``ICL_ALIGN``
fixed (the layout's frame includes a yaw, "x along the back wall", that the automatic alignment does not
estimate). The automatic ``mapper.datasets.estimate_gravity_alignment`` (what ``cogreal demo`` applies to
real data) is run beside it as a check; its distance from ``ICL_ALIGN`` goes into the JSON row
(``auto_align_*``: 0.25 deg between the two "up" directions, floor 0.6 cm apart).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from eval_corpus import SceneMeta, load_scene  # noqa: E402
from eval_corpus._scenes import write_scene  # noqa: E402
from mapper.semantics import LiveConfig, PublishConfig, SemanticsConfig, run_live_mapping  # noqa: E402
from scene_model import SceneLayout, SceneModel, open_store  # noqa: E402

ICL_DATA = ROOT.parent / "shared" / "data" / "icl_livingroom1_micro"
ICL_ALIGN = (
    (0.96088, 0.00682, -0.27688, 0.0),
    (0.27697, -0.02852, 0.96046, 0.0),
    (-0.00134, -0.99957, -0.02930, 0.44967),
    (0.0, 0.0, 0.0, 1.0),
)
"""world_aligned <- world_dataset (rows); see the module docstring."""


def _box(
    oid: int,
    label: str,
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    rgb: tuple[float, float, float],
    **attrs: str,
) -> dict[str, object]:
    return {
        "id": oid,
        "label": label,
        "center": [round((a + b) / 2, 3) for a, b in zip(lo, hi, strict=True)],
        "size": [round(b - a, 3) for a, b in zip(lo, hi, strict=True)],
        "yaw": 0.0,
        "color": list(rgb),
        "attributes": dict(attrs),
    }


ICL_LAYOUT = SceneLayout.model_validate(
    {
        "name": "icl_livingroom",
        "description": "ICL-NUIM living room 1 (first 211 frames): an armchair by the curtains, a low "
        "wooden cabinet along the back wall with a vase on it, a wall-mounted TV above it; hand-annotated",
        "room": {"min": [-1.9, -0.3, 0.0], "max": [1.8, 2.12, 2.6]},
        "wall_color": [0.8, 0.8, 0.78],
        "floor_color": [0.6, 0.35, 0.15],
        "objects": [
            _box(
                1,
                "chair",
                (-0.38, 1.22, 0.0),
                (0.33, 1.94, 0.85),
                (0.8, 0.8, 0.8),
                color="white",
                material="metal frame",
            ),
            _box(
                2,
                "cabinet",
                (0.31, 1.50, 0.0),
                (1.60, 2.05, 0.51),
                (0.2, 0.12, 0.07),
                color="brown",
                material="wood",
            ),
            _box(3, "vase", (1.21, 1.74, 0.51), (1.36, 1.93, 0.82), (0.75, 0.78, 0.8), color="white"),
            _box(4, "tv", (0.74, 2.05, 0.84), (1.68, 2.11, 1.32), (0.02, 0.02, 0.02), color="black"),
        ],
        "places": [  # floor points inside the observed part of the room
            {"name": "window", "point": [-1.3, 0.6, 0.0]},
            {"name": "tv corner", "point": [1.2, 0.9, 0.0]},
            {"name": "charging dock", "point": [0.0, 0.3, 0.0]},
        ],
    }
)


def record_icl(
    data: Path, out: Path, rate_hz: float, interval_s: float, model: str = "centernet"
) -> dict[str, object]:
    """Map the real ICL living room with the learned segmenter; export ``icl_livingroom_mapped``."""
    from mapper.datasets import AlignedDataset, GravityAlignConfig, open_dataset
    from mapper.semantics import LearnedSegmenter, LearnedSegmenterConfig

    target = "icl_livingroom_mapped"
    raw = open_dataset(str(data))
    auto = auto_alignment_check(raw)
    # the layout is annotated in ICL_ALIGN's frame (its yaw too): map in exactly that frame
    dataset = AlignedDataset(raw, ICL_ALIGN)
    seg_cfg = LearnedSegmenterConfig(model=model)  # type: ignore[arg-type]
    segmenter = LearnedSegmenter(seg_cfg)
    cfg = LiveConfig(
        semantics=SemanticsConfig(rate_hz=rate_hz, clock="dataset", synchronous=True),
        publish=PublishConfig(interval_s=interval_s, clock="dataset", scene_id=target),
        gaussians=False,
        pace=None,
        segmenter="learned",
        learned=seg_cfg,
        gravity_align=GravityAlignConfig(mode="off"),  # aligned above, by ICL_ALIGN
    )
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/record.db"
        t0 = time.perf_counter()
        result = run_live_mapping(dataset, url, config=cfg, segmenter=segmenter)
        wall = time.perf_counter() - t0
        store = open_store(url)
        try:
            versions: list[SceneModel] = [store.at_version(v, target) for v in store.versions(target)]
        finally:
            store.close()
    meta = SceneMeta(
        name=target,
        source="mapper",
        generator=(
            f"bench/record_scenes.py: mapper.semantics.run_live_mapping on {data.name} ({len(dataset)} "
            f"real frames, 640x480, the dataset's trajectory as external poses, gravity-aligned by "
            f"ICL_ALIGN), learned segmenter ({seg_cfg.model} COCO detector + depth masks, min score "
            f"{seg_cfg.min_score:g}) at {rate_hz:g} Hz (dataset clock, synchronous), a version every "
            f"{interval_s:g} s; layout hand-annotated (ICL_LAYOUT)"
        ),
    )
    write_scene(out / target, ICL_LAYOUT, versions, meta)
    return (
        _summary(target, ICL_LAYOUT, out, result, versions, wall)
        | {
            "segmenter": "learned",
            "segmenter_requests": result.segmenter.completed if result.segmenter else 0,
            "segmenter_mean_latency_s": round(result.segmenter.mean_latency_s, 3)
            if result.segmenter
            else None,
        }
        | auto
    )


def auto_alignment_check(raw: Any) -> dict[str, object]:
    """How far ``mapper.datasets.estimate_gravity_alignment`` (what ``cogreal demo`` uses on real data)
    is from the hand-fixed ``ICL_ALIGN``: the angle between their "up" and the floor heights."""
    import numpy as np

    from mapper.datasets import estimate_gravity_alignment
    from mapper.datasets._align import angle_deg

    a = estimate_gravity_alignment(raw)
    hand = np.asarray(ICL_ALIGN, np.float64)
    return {
        "auto_align_method": a.method,
        "auto_align_up_vs_icl_align_deg": round(angle_deg(a.up_dataset, hand[2, :3]), 3),
        "auto_align_floor_vs_icl_align_cm": round(float(100 * (a.floor_height + hand[2, 3])), 2),
    }


def record(
    name: str, scenes: Path, out: Path, size: tuple[int, int], frames: int, rate_hz: float, interval_s: float
) -> dict[str, object]:
    layout_path = scenes / name / "layout.json"
    layout = SceneLayout.model_validate_json(layout_path.read_text())
    target = f"{name}_mapped"
    cfg = LiveConfig(
        semantics=SemanticsConfig(rate_hz=rate_hz, clock="dataset", synchronous=True),
        publish=PublishConfig(interval_s=interval_s, clock="dataset", scene_id=target),
        synthetic_size=size,
        synthetic_frames=frames,
        gaussians=False,  # the Gaussians do not enter the Scene Model's objects; too slow on 2 cores
        pace=None,
        segmenter="ground-truth",
    )
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/record.db"
        t0 = time.perf_counter()
        result = run_live_mapping(str(layout_path), url, config=cfg)
        wall = time.perf_counter() - t0
        store = open_store(url)
        try:
            versions: list[SceneModel] = [store.at_version(v, target) for v in store.versions(target)]
        finally:
            store.close()
    meta = SceneMeta(
        name=target,
        source="mapper",
        generator=(
            f"bench/record_scenes.py: mapper.semantics.run_live_mapping on {name}/layout.json, "
            f"synthetic renderer {size[0]}x{size[1]}, {frames} orbit frames, ground-truth segmenter "
            f"at {rate_hz:g} Hz (dataset clock, synchronous), a version every {interval_s:g} s"
        ),
    )
    write_scene(out / target, layout, versions, meta)
    return _summary(target, layout, out, result, versions, wall)


def _summary(
    target: str, layout: SceneLayout, out: Path, result: Any, versions: list[SceneModel], wall: float
) -> dict[str, object]:
    scene = load_scene(out / target)  # validates the export and computes the IoU association
    last = scene.latest
    matched = sum(1 for v in scene.gt_of.values() if v is not None)
    kinds: dict[str, int] = {}
    for e in scene.events():
        kinds[e.kind] = kinds.get(e.kind, 0) + 1
    return {
        "scene": target,
        "layout_objects": len(layout.objects),
        "frames": result.frames,
        "versions": len(versions),
        "objects_last": len(last.objects),
        "active_last": len(last.active_objects),
        "matched_gt": matched,
        "merges": len(last.merges),
        "splits": len(last.splits),
        "events": kinds,
        "label_splats": result.label_splats,
        "segmenter_dropped": result.segmenter.dropped if result.segmenter else 0,
        "wall_s": round(wall, 1),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", default="living_room,office", help="comma-separated layout names")
    p.add_argument("--from", dest="src", type=Path, default=ROOT / "eval_corpus" / "scenes")
    p.add_argument(
        "--out",
        type=Path,
        default=ROOT / "out" / "scenes",
        help="eval_corpus/scenes replaces the committed scenes",
    )
    p.add_argument("--size", default="160x120", help="renderer width x height")
    p.add_argument("--frames", type=int, default=90, help="orbit frames (30 fps dataset clock)")
    p.add_argument("--rate", type=float, default=10.0, help="segmentations per dataset second")
    p.add_argument("--interval", type=float, default=0.3, help="dataset seconds between versions")
    p.add_argument("--icl", type=Path, default=ICL_DATA, help="the ICL data for --scenes icl_livingroom")
    p.add_argument("--icl-rate", type=float, default=5.0, help="ICL: learned segmentations per second")
    p.add_argument("--icl-interval", type=float, default=0.5, help="ICL: dataset seconds between versions")
    p.add_argument("--icl-model", default="centernet", choices=["centernet", "nanodet"], help="ICL: detector")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "bench_record_scenes.json")
    args = p.parse_args()
    w, h = (int(x) for x in args.size.lower().split("x"))
    rows = []
    for name in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        if name == "icl_livingroom" and not args.icl.is_dir():
            print(
                f"skipped icl_livingroom: no data at {args.icl} (the committed scene stays)", file=sys.stderr
            )
            continue
        target = args.out / f"{name}_mapped"
        if target.exists():
            shutil.rmtree(target)
        if name == "icl_livingroom":
            rows.append(record_icl(args.icl, args.out, args.icl_rate, args.icl_interval, args.icl_model))
        else:
            rows.append(record(name, args.src, args.out, (w, h), args.frames, args.rate, args.interval))
        r = rows[-1]
        print(
            f"{r['scene']:<22} frames {r['frames']:>4}  versions {r['versions']:>3}  objects "
            f"{r['objects_last']:>3} (active {r['active_last']}, {r['matched_gt']} matched to the "
            f"{r['layout_objects']} in the layout)  merges {r['merges']}  events {r['events']}  "
            f"{r['wall_s']} s",
            flush=True,
        )
    kept = []  # rows of scenes not re-recorded now stay
    if args.json.is_file():
        done = {r["scene"] for r in rows}
        kept = [r for r in json.loads(args.json.read_text()) if r.get("scene") not in done]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(kept + rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
