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


@pytest.mark.parametrize("name", ["living_room", "office", "lab", "warehouse"])
def test_the_robot_can_leave_its_pose_in_every_version(name: str) -> None:
    """Checked with the tools' own planner grid (robot radius and inflation as deployed): the robot's
    published pose is on free floor, never boxed in by furniture, and the free region it stands in is
    most of the map (all of it but small pockets at the last version, where most cases are asked)."""
    from tools import SceneView, ToolConfig
    from tools._planning import build_grid

    scene = load_scene(ROOT / name)
    config = ToolConfig()
    for model in scene.versions:
        assert model.robot is not None
        grid = build_grid(SceneView(model), config)
        x, y = model.robot.position[:2]
        cell = grid.cell(x, y)
        assert grid.is_free(cell), (name, model.version, (x, y))
        region = grid.labels == grid.labels[cell]
        share = float(region.sum()) / float((~grid.blocked).sum())
        assert share >= (0.9 if model.version == scene.latest.version else 0.75), (name, model.version, share)
