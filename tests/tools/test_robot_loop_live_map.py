"""The robot-loop benchmark's copy of the live map's per-object quality onto its scene
(``bench/_live_map.py``): each ground-truth object carries the quality of the live object that is it
*now*, or none."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from scene_model import AABB, ObjectQuality, ObjectStatus, SceneLayout, SceneObject

# by path: bench/ is not a package (and its mapper.py would shadow the project's mapper on sys.path)
_SPEC = importlib.util.spec_from_file_location(
    "bench_live_map", Path(__file__).resolve().parents[2] / "bench" / "_live_map.py"
)
assert _SPEC is not None and _SPEC.loader is not None
_live_map = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = _live_map
_SPEC.loader.exec_module(_live_map)
synced_objects = _live_map.synced_objects


def _obj(
    oid: int, label: str, x: float, psnr: float | None, status: ObjectStatus = ObjectStatus.ACTIVE
) -> SceneObject:
    q = (
        ObjectQuality()
        if psnr is None
        else ObjectQuality(psnr_db=psnr, views=1, pixels=100, last_observed=1.0)
    )
    return SceneObject(
        id=oid,
        label=label,
        label_confidence=0.9,
        centroid=(x, 1.0, 0.5),
        aabb=AABB(min=(x - 0.1, 0.9, 0.4), max=(x + 0.1, 1.1, 0.6)),
        coverage=0.0 if psnr is None else 0.5,
        quality=q,
        first_seen=0.0,
        last_seen=1.0,
        status=status,
    )


LAYOUT = SceneLayout.model_validate(
    {
        "name": "two books",
        "room": {"min": [0, 0, 0], "max": [4, 4, 3]},
        "objects": [
            {
                "id": 1,
                "label": "book",
                "center": [1.0, 1.0, 0.5],
                "size": [0.2, 0.2, 0.2],
                "color": [1, 0, 0],
            },
            {
                "id": 2,
                "label": "book",
                "center": [1.25, 1.0, 0.5],
                "size": [0.2, 0.2, 0.2],
                "color": [0, 1, 0],
            },
        ],
    }
)


def test_an_object_whose_live_instance_went_away_has_no_quality() -> None:
    """Two books side by side; the live map first has one instance each, then merges them into one (the
    neighbour's). The benchmark's second book must not keep the number of the live instance that no
    longer exists (it did: it became the lowest-PSNR re-observation target that no mission could
    re-measure, ``not_reobserved``). Fails on the old copy (unmatched objects kept theirs)."""
    bench = (_obj(10, "book", 1.0, None), _obj(20, "book", 1.25, None), _obj(30, "rug", 2.0, 12.0))
    gt_of: dict[int, int | None] = {10: 1, 20: 2, 30: None}
    first = synced_objects(bench, (_obj(5, "book", 1.0, 22.0), _obj(6, "book", 1.25, 15.0)), LAYOUT, gt_of)
    assert [o.quality.psnr_db for o in first] == [22.0, 15.0, 12.0]
    merged = (_obj(5, "book", 1.12, 21.0),)  # 6 absorbed into 5: only one live book, nearest to book 1
    after = synced_objects(first, merged, LAYOUT, gt_of)
    assert after[0].quality.psnr_db == 21.0
    assert after[1].quality == ObjectQuality() and after[1].coverage == 0.0
    assert after[2].quality.psnr_db == 12.0  # not a ground-truth object: kept
