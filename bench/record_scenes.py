"""Re-record evaluation scenes from the mapper's real output (issue 7 section 6, issue 5 section 1).

For each named scene, the mapper maps the scene's ground-truth layout with its synthetic RGB-D renderer
(``mapper.semantics.run_live_mapping``: TSDF fusion on the renderer's poses, the ground-truth segmenter,
instances, Label Splats, per-object quality) and publishes Scene Model versions into a fresh SQLite
store; the published versions are then exported to ``<out>/<scene>_mapped/`` as an evaluation scene
(``layout.json`` copied, ``versions.jsonl`` = the store's versions, ``meta.json`` with
``"source": "mapper"`` and no ``gt_of``, so the corpus associates online ids by box IoU).

```
.venv/bin/python bench/record_scenes.py                         # living_room and office, defaults below
.venv/bin/python bench/record_scenes.py --scenes lab --size 160x120 --frames 90
python -m eval_corpus                                           # then regenerate the cases
```

Prints a table and writes ``bench/record_scenes.json``. Segmentation is synchronous on the dataset
clock and versions are cut on the dataset clock, so a rerun publishes the same versions with the same
object ids, labels, statuses and merges (checked for living_room: identical), but the mapper's threaded
fusion moves centroids and boxes by up to ~2 mm and ``mapper.fps`` is wall-clock; that is why the
exported versions are committed and the corpus generator reads them rather than re-running the mapper.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from eval_corpus import SceneMeta, load_scene  # noqa: E402
from eval_corpus._scenes import write_scene  # noqa: E402
from mapper.semantics import LiveConfig, PublishConfig, SemanticsConfig, run_live_mapping  # noqa: E402
from scene_model import SceneLayout, SceneModel, open_store  # noqa: E402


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
    p.add_argument("--out", type=Path, default=ROOT / "eval_corpus" / "scenes")
    p.add_argument("--size", default="160x120", help="renderer width x height")
    p.add_argument("--frames", type=int, default=90, help="orbit frames (30 fps dataset clock)")
    p.add_argument("--rate", type=float, default=10.0, help="segmentations per dataset second")
    p.add_argument("--interval", type=float, default=0.3, help="dataset seconds between versions")
    p.add_argument("--json", type=Path, default=ROOT / "bench" / "record_scenes.json")
    args = p.parse_args()
    w, h = (int(x) for x in args.size.lower().split("x"))
    rows = []
    for name in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        target = args.out / f"{name}_mapped"
        if target.exists():
            shutil.rmtree(target)
        rows.append(record(name, args.src, args.out, (w, h), args.frames, args.rate, args.interval))
        r = rows[-1]
        print(
            f"{r['scene']:<22} frames {r['frames']:>4}  versions {r['versions']:>3}  objects "
            f"{r['objects_last']:>3} (active {r['active_last']}, {r['matched_gt']} matched to the "
            f"{r['layout_objects']} in the layout)  merges {r['merges']}  events {r['events']}  "
            f"{r['wall_s']} s",
            flush=True,
        )
    args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
