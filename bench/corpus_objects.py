"""Per-object table of the mapped evaluation scenes (``eval_corpus/scenes/*_mapped``): what the mapper
published for each ground-truth object at the scene's last version.

    .venv/bin/python bench/corpus_objects.py [--scenes DIR] [--out out/bench_corpus_objects.json]

Per layout object (label#id): the online object the corpus associates with it (box IoU, as the corpus
generator does; none: not found), its label, centroid error (published centroid vs the layout box centre,
cm), published coverage (fraction of the object's surface observed, %), and its quality views, mask pixels
and PSNR (``quality_report``'s numbers). Reads the committed versions: no mapping run. The ground-truth
semantic coverage of the synthetic scenes' surfaces is ``bench/semantic_quality.py --layout``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from eval_corpus._scenes import EvalScene, load_scene  # noqa: E402


def table(scene: EvalScene) -> list[dict[str, Any]]:
    last = scene.latest
    by_gt: dict[int, list[Any]] = {}
    for o in last.objects:
        g = scene.gt_of.get(o.id)
        if g is not None and o.status.value == "active":
            by_gt.setdefault(g, []).append(o)
    rows = []
    for g in scene.layout.objects:
        cands = by_gt.get(g.id, [])
        o = max(cands, key=lambda c: (c.quality.pixels or 0, c.coverage)) if cands else None
        row: dict[str, Any] = {"object": f"{g.label}#{g.id}", "online_ids": [c.id for c in cands]}
        if o is not None:
            row.update(
                label=o.label,
                centroid_error_cm=round(100 * math.dist(o.centroid, g.center), 1),
                coverage=round(100 * o.coverage, 1),
                views=o.quality.views,
                pixels=o.quality.pixels,
                psnr_db=None if o.quality.psnr_db is None else round(o.quality.psnr_db, 1),
            )
        rows.append(row)
    return rows


def markdown(name: str, rows: list[dict[str, Any]]) -> str:
    out = [
        f"{name}:",
        "",
        "| object | online id(s) | label | centroid error cm | coverage % | views | pixels | PSNR dB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "label" not in r:
            out.append(f"| {r['object']} | none | - | - | - | - | - | - |")
            continue
        ids = ", ".join(str(i) for i in r["online_ids"])
        out.append(
            f"| {r['object']} | {ids} | {r['label']} | {r['centroid_error_cm']} | {r['coverage']} | "
            f"{r['views']} | {r['pixels']} | {r['psnr_db']} |"
        )
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=Path, default=ROOT / "eval_corpus" / "scenes")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_corpus_objects.json")
    a = ap.parse_args()
    result: dict[str, Any] = {}
    for folder in sorted(a.scenes.glob("*_mapped")):
        scene = load_scene(folder)
        rows = table(scene)
        found = [r for r in rows if "label" in r]
        errs = [r["centroid_error_cm"] for r in found]
        result[scene.name] = {
            "version": scene.latest.version,
            "generator": scene.meta.generator,
            "layout_objects": len(rows),
            "found": len(found),
            "centroid_error_cm_mean": round(sum(errs) / len(errs), 2) if errs else None,
            "coverage_mean": round(sum(r["coverage"] for r in found) / len(found), 1) if found else None,
            "per_object": rows,
        }
        print(markdown(scene.name, rows) + "\n")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: {x: v[x] for x in ("found", "layout_objects", "centroid_error_cm_mean",
                                             "coverage_mean")} for k, v in result.items()}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
