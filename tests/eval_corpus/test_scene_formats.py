"""The scene files work for their other readers: the mapper's synthetic renderer reads the layouts,
and a scene whose versions came from the mapper (no ``gt_of``) is associated with its layout by IoU."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import eval_corpus
from eval_corpus import associate, load_scene

ROOT = Path(eval_corpus.__file__).parent / "scenes"


@pytest.mark.parametrize("name", ["living_room", "office", "lab", "warehouse"])
def test_the_mapper_renders_the_layouts(name: str) -> None:
    from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset

    ds = SyntheticDataset(
        ROOT / name / "layout.json",
        intrinsics=Intrinsics(width=96, height=72, fx=80.0, fy=80.0, cx=47.5, cy=35.5),
        trajectory=OrbitTrajectory(frames=3),
    )
    frame = ds[0]
    assert frame.depth.shape == (72, 96) and float((frame.depth > 0).mean()) > 0.5
    assert frame.instance is not None
    seen = {int(v) - 1 for v in np.unique(frame.instance) if v > 0}
    assert len(seen) >= 2
    assert seen <= {o.id for o in ds.layout.objects}


def test_mapper_output_without_association_is_matched_by_iou(tmp_path: Path) -> None:
    src = ROOT / "office"
    dst = tmp_path / "office"
    dst.mkdir()
    for f in ("layout.json", "versions.jsonl"):
        (dst / f).write_bytes((src / f).read_bytes())
    meta = json.loads((src / "meta.json").read_text())
    given = {int(k): v for k, v in meta.pop("gt_of").items()}
    meta["source"] = "mapper"
    (dst / "meta.json").write_text(json.dumps(meta))
    scene = load_scene(dst)
    assert scene.meta.source == "mapper"
    active = [o.id for o in scene.latest.active_objects if given[o.id] is not None]
    agree = sum(scene.gt_of[i] == given[i] for i in active)
    assert agree / len(active) > 0.9
    assert associate(scene.layout, scene.latest) == scene.gt_of
