"""Per-view rows of ``bench/robot_loop.py``'s re-observation missions: for each measured mission, every
view of the object's window in the "after" version, classified by the reinspect report's same-views rule
(``tools._reinspect.view_pairs``: ``same`` / ``new`` / left out) with its PSNR before (the start's
rendering; for a new view the mission's baseline rendering, else the prediction) and after, and the map
generation of each rendering.

    python bench/reinspect_views.py --run out/robot_loop_sim.json --db /tmp/robot_loop_XXXX/loop.db
        [--out out/robot_loop_sim.json]

``bench/robot_loop.py`` writes these rows itself (``reobs[i].views``) and its store's path (``store``);
this script adds them to a run written before it did, from that run's store (the versions are found by
the row's ``version_before`` / ``version_after`` when present, else by the row's exact window PSNRs).
A benchmark helper, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scene_model import ObjectQuality, SceneStoreAPI, open_store  # noqa: E402
from tools._reinspect import pooled_psnr, view_pairs  # noqa: E402


def _db(sse: float | None, pixels: int) -> float | None:
    v = None if sse is None else pooled_psnr(sse, pixels)
    return None if v is None else round(v, 2)


def view_rows(
    before: ObjectQuality, after: ObjectQuality, baseline: str | None = None
) -> list[dict[str, Any]]:
    """One row per view of ``after``'s window (``view_pairs``; ``baseline``: the mission's baseline key),
    PSNRs rounded to 0.01 dB; ``before_from`` says which "before" was used; a new view also shows its
    prediction's PSNR and its baseline's, whichever were published."""
    scores = {s.view: s for s in after.view_scores}
    out = []
    for p in view_pairs(before, after, baseline):
        row: dict[str, Any] = {
            "view": p.view,
            "kind": p.kind,
            "pixels": p.pixels,
            "before_db": _db(p.before_sse, p.pixels),
            "after_db": _db(p.after_sse, p.pixels),
            "before_generation": p.before_generation,
            "after_generation": p.after_generation,
            "before_from": p.before_from,
        }
        s = scores[p.view]
        if p.kind in ("new", "unpredicted"):
            row["predicted_db"] = _db(s.predicted_sse, p.pixels)
            row["predicted_generation"] = s.predicted_generation
            mine = [b for b in s.baselines if b.key == baseline]
            row["baseline_db"] = _db(mine[0].sse, p.pixels) if mine else None
            row["baseline_generation"] = mine[0].generation if mine else None
        out.append(row)
    return out


def _find(store: SceneStoreAPI, scene_id: str, row: dict[str, Any]) -> tuple[Any, Any] | None:
    oid = row["object_id"]
    vb, va = row.get("version_before"), row.get("version_after")
    if vb is not None and va is not None:
        b, a = store.at_version(vb, scene_id).object(oid), store.at_version(va, scene_id).object(oid)
        return None if b is None or a is None else (b.quality, a.quality)
    before = after = None
    for v in store.versions(scene_id):
        o = store.at_version(v, scene_id).object(oid)
        if o is None or o.quality.psnr_db is None:
            continue
        if before is None and o.quality.psnr_db == row.get("psnr_before_db"):
            before = o.quality
        elif before is not None and o.quality.psnr_db == row.get("psnr_after_db"):
            after = o.quality
            break
    return None if before is None or after is None else (before, after)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a bench/robot_loop.py output")
    ap.add_argument("--db", type=Path, required=True, help="that run's loop.db")
    ap.add_argument("--scene-id", default="living_room")
    ap.add_argument("--out", type=Path, default=None, help="where to write (default: --run)")
    a = ap.parse_args()
    run = json.loads(a.run.read_text())
    store = open_store(f"sqlite:///{a.db}")
    try:
        found = 0
        for row in run["reobs"]:
            if row.get("outcome") != "measured":
                continue
            got = _find(store, a.scene_id, row)
            if got is not None:
                row["views"] = view_rows(*got)
                found += 1
    finally:
        store.close()
    (a.out or a.run).write_text(json.dumps(run, indent=1) + "\n")
    print(
        f"per-view rows for {found} of {sum(r.get('outcome') == 'measured' for r in run['reobs'])} missions"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
