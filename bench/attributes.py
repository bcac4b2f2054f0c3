"""Per-object attribute accuracy of mapped scenes against their layouts.

For each recorded scene (``<dir>/<scene>_mapped/``, written by ``bench/record_scenes.py``), the newest
version's objects are associated with the layout's objects the way the corpus does it (box IoU,
``eval_corpus.load_scenes``: ``gt_of``) and compared:

- colour: the mapped ``attributes.color.name`` against the layout's ``attributes.color`` (objects the
  layout gives a colour name);
- support: the mapped support (floor, or the object it rests on, translated to the layout's id) against
  the support measured on the layout's own boxes (``scene_model.with_attributes``);
- height: |mapped height - layout height| (top above the floor), median and p90.

```
python bench/attributes.py --scenes out/scenes --json out/bench_attributes.json
python bench/attributes.py --scenes eval_corpus/scenes          # the committed recordings (no attributes yet)
```
Prints a table and writes the JSON rows. Measured rows (frame pixels vs fused voxels, on re-recorded
scenes): ``bench/attributes.json``; the table is in docs/agent_benchmark.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from statistics import median
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from eval_corpus import load_scenes  # noqa: E402
from sandbox._replay import gt_scene_model  # noqa: E402


def scene_row(name: str, sc: Any) -> dict[str, Any]:
    latest = sc.latest
    gt_of: dict[int, int] = dict(sc.gt_of or {})
    gt = {o.id: o for o in gt_scene_model(sc).objects}
    layout = {o.id: o for o in sc.layout.objects}
    col_n = col_ok = col_missing = 0
    sup_n = sup_ok = 0
    dh: list[float] = []
    confusions: dict[str, int] = {}
    for o in latest.active_objects:
        g = gt_of.get(o.id)
        if g is None or g not in gt:
            continue
        want = layout[g].attributes.get("color")
        att = o.attributes
        if want:
            col_n += 1
            got = att.color.name if att is not None and att.color is not None else None
            if got is None:
                col_missing += 1
            elif got == want:
                col_ok += 1
            else:
                key = f"{want}->{got}"
                confusions[key] = confusions.get(key, 0) + 1
        gs = gt[g].attributes.support if gt[g].attributes is not None else None
        ms = att.support if att is not None else None
        if gs is not None and ms is not None and gs.kind != "unknown":
            sup_n += 1
            mapped_base = gt_of.get(ms.object_id) if ms.object_id is not None else None
            if gs.kind == ms.kind and (gs.kind == "floor" or mapped_base == gs.object_id):
                sup_ok += 1
        if att is not None and att.size is not None and gt[g].attributes is not None:
            gsz = gt[g].attributes.size
            if gsz is not None:
                dh.append(abs(att.size.height - gsz.height))
    dh.sort()
    return {
        "scene": name,
        "version": latest.version,
        "matched_objects": sum(1 for o in latest.active_objects if gt_of.get(o.id) is not None),
        "color_objects": col_n,
        "color_accuracy": round(col_ok / col_n, 4) if col_n else None,
        "color_missing": col_missing,
        "color_confusions": dict(sorted(confusions.items(), key=lambda kv: -kv[1])),
        "support_objects": sup_n,
        "support_accuracy": round(sup_ok / sup_n, 4) if sup_n else None,
        "height_err_m_median": round(median(dh), 4) if dh else None,
        "height_err_m_p90": round(dh[int(0.9 * (len(dh) - 1))], 4) if dh else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=Path, default=ROOT / "out" / "scenes", help="folder of recorded scenes")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "bench_attributes.json")
    a = p.parse_args(argv)
    scenes = load_scenes(a.scenes)
    rows = [scene_row(n, sc) for n, sc in sorted(scenes.items()) if n.endswith("_mapped")]
    for r in rows:
        print(
            f"{r['scene']:24s} v{r['version']:<3d} matched {r['matched_objects']:3d}  colour "
            f"{r['color_accuracy']} of {r['color_objects']} (missing {r['color_missing']})  support "
            f"{r['support_accuracy']} of {r['support_objects']}  height err median {r['height_err_m_median']} m"
            f" p90 {r['height_err_m_p90']} m  confusions {r['color_confusions']}"
        )
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
