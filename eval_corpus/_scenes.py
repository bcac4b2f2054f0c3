"""Evaluation scenes on disk: ``<scenes>/<name>/{layout.json, versions.jsonl, meta.json}``.

- ``layout.json``: the ground truth, a ``scene_model.SceneLayout`` (schema_version 1.0).
- ``versions.jsonl``: the online Scene Model, one ``scene_model.SceneModel`` per line, ascending
  versions, as the mapper published them (synthetic here; the mapper's recorded output drops in).
- ``meta.json``: ``SceneMeta``: where the versions came from and, optionally, the association of
  online ids with ground-truth ids. When ``gt_of`` is absent (a real mapper run), it is computed
  from box overlap with the layout at the last version.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from scene_model import AABB, ObjectStatus, SceneLayout, SceneModel

from ._errors import SceneFormatError

SCENE_FORMAT_VERSION: Literal["1.0"] = "1.0"


class SceneMeta(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    format_version: Literal["1.0"] = SCENE_FORMAT_VERSION
    name: str = Field(min_length=1)
    source: Literal["synthetic", "mapper"] = Field(description="who produced versions.jsonl")
    generator: str = Field(default="", description="program and seed, or the mapper run")
    gt_of: dict[int, int | None] | None = Field(
        default=None,
        description="online id -> ground-truth id (None: a ghost); computed from IoU when absent",
    )


class MapEvent(BaseModel):
    """A change of the map between two consecutive versions that can invalidate a reference."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["merge", "removal", "relabel", "split", "move", "reuse"]
    version: int
    object_id: int = Field(description="the id whose meaning changed")
    successor_ids: tuple[int, ...] = Field(default=(), description="merge survivor / split results")
    old_label: str = ""
    new_label: str = ""


@dataclass(frozen=True)
class EvalScene:
    name: str
    layout: SceneLayout
    versions: tuple[SceneModel, ...]
    meta: SceneMeta
    gt_of: dict[int, int | None]

    @property
    def latest(self) -> SceneModel:
        return self.versions[-1]

    def at(self, version: int) -> SceneModel:
        for v in self.versions:
            if v.version == version:
                return v
        raise KeyError(version)

    def events(self) -> list[MapEvent]:
        return derive_events(self.versions)


def box_iou(a: AABB, b: AABB) -> float:
    """Volume IoU of two axis-aligned boxes (0 when disjoint or degenerate)."""
    inter = 1.0
    for k in range(3):
        lo, hi = max(a.min[k], b.min[k]), min(a.max[k], b.max[k])
        if hi <= lo:
            return 0.0
        inter *= hi - lo
    va = (a.max[0] - a.min[0]) * (a.max[1] - a.min[1]) * (a.max[2] - a.min[2])
    vb = (b.max[0] - b.min[0]) * (b.max[1] - b.min[1]) * (b.max[2] - b.min[2])
    union = va + vb - inter
    return inter / union if union > 0 else 0.0


def associate(layout: SceneLayout, model: SceneModel, min_iou: float = 0.1) -> dict[int, int | None]:
    """Online id -> ground-truth id by the largest box IoU (at least ``min_iou``), for mapper output."""
    gt_boxes = [(o.id, o.aabb()) for o in layout.objects]
    out: dict[int, int | None] = {}
    for obj in model.objects:
        best, best_id = min_iou, None
        for gid, box in gt_boxes:
            iou = box_iou(obj.aabb, box)
            if iou >= best:
                best, best_id = iou, gid
        out[obj.id] = best_id
    return out


def derive_events(versions: Sequence[SceneModel]) -> list[MapEvent]:
    """Merges, splits, removals, relabels, moves (an active object whose box kept its size and
    label while its centre shifted at least ``MOVE_M`` on the floor) and id reuse (an id that is
    active again with a later ``first_seen``: a new object under an old id), read off consecutive
    versions."""
    events: list[MapEvent] = []
    for prev, cur in itertools.pairwise(versions):
        for m in cur.merges:
            if m.version == cur.version:
                events.append(
                    MapEvent(
                        kind="merge",
                        version=cur.version,
                        object_id=m.absorbed_id,
                        successor_ids=(m.survivor_id,),
                    )
                )
        split_sources = set()
        for s in cur.splits:
            if s.version == cur.version:
                split_sources.add(s.source_id)
                events.append(
                    MapEvent(
                        kind="split", version=cur.version, object_id=s.source_id, successor_ids=s.result_ids
                    )
                )
        before = {o.id: o for o in prev.objects}
        for o in cur.objects:
            old = before.get(o.id)
            if (
                old is not None
                and o.status is ObjectStatus.ACTIVE
                and old.status is not ObjectStatus.ABSORBED
                and o.first_seen > old.first_seen
            ):
                events.append(
                    MapEvent(
                        kind="reuse",
                        version=cur.version,
                        object_id=o.id,
                        old_label=old.label,
                        new_label=o.label,
                    )
                )
                continue
            if old is None or old.status is not ObjectStatus.ACTIVE:
                continue
            if o.status is ObjectStatus.REMOVED and o.id not in split_sources:
                events.append(
                    MapEvent(kind="removal", version=cur.version, object_id=o.id, old_label=old.label)
                )
            elif o.status is ObjectStatus.ACTIVE and o.label == old.label and _moved(old.aabb, o.aabb):
                events.append(MapEvent(kind="move", version=cur.version, object_id=o.id))
            elif o.status is ObjectStatus.ACTIVE and o.label != old.label:
                events.append(
                    MapEvent(
                        kind="relabel",
                        version=cur.version,
                        object_id=o.id,
                        old_label=old.label,
                        new_label=o.label,
                    )
                )
    return events


MOVE_M = 1.0


def _moved(a: AABB, b: AABB) -> bool:
    shift = math.dist(a.center[:2], b.center[:2])
    same_size = all(abs(a.size[k] - b.size[k]) <= 0.25 * max(a.size[k], b.size[k], 0.05) for k in range(2))
    return shift >= MOVE_M and same_size


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SceneFormatError("file is missing", path=str(path)) from exc
    except json.JSONDecodeError as exc:
        raise SceneFormatError(f"not JSON: {exc.msg}", path=str(path), line=exc.lineno) from exc


def _first_error(exc: ValidationError) -> tuple[str, str]:
    err = exc.errors()[0]
    return ".".join(str(p) for p in err["loc"]), str(err["msg"])


def load_scene(folder: str | Path) -> EvalScene:
    """Read and validate one scene folder; ``SceneFormatError`` names the file, line and field."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SceneFormatError("not a scene folder", path=str(folder))
    try:
        meta = SceneMeta.model_validate(_read_json(folder / "meta.json"))
    except ValidationError as exc:
        loc, msg = _first_error(exc)
        raise SceneFormatError(msg, path=str(folder / "meta.json"), field=loc) from exc
    try:
        layout = SceneLayout.model_validate(_read_json(folder / "layout.json"))
    except ValidationError as exc:
        loc, msg = _first_error(exc)
        raise SceneFormatError(msg, path=str(folder / "layout.json"), field=loc) from exc
    vpath = folder / "versions.jsonl"
    if not vpath.is_file():
        raise SceneFormatError("file is missing", path=str(vpath))
    versions: list[SceneModel] = []
    for n, line in enumerate(vpath.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            model = SceneModel.model_validate_json(line)
        except ValidationError as exc:
            loc, msg = _first_error(exc)
            raise SceneFormatError(msg, path=str(vpath), line=n, field=loc) from exc
        if versions and model.version <= versions[-1].version:
            raise SceneFormatError(
                f"version {model.version} is not greater than {versions[-1].version}",
                path=str(vpath),
                line=n,
                field="version",
            )
        versions.append(model)
    if not versions:
        raise SceneFormatError("no Scene Model versions", path=str(vpath))
    gt_of = meta.gt_of if meta.gt_of is not None else associate(layout, versions[-1])
    return EvalScene(name=meta.name, layout=layout, versions=tuple(versions), meta=meta, gt_of=dict(gt_of))


def load_scenes(root: str | Path, names: Iterable[str] | None = None) -> dict[str, EvalScene]:
    root = Path(root)
    if not root.is_dir():
        raise SceneFormatError("scenes folder does not exist", path=str(root))
    wanted = (
        sorted(names)
        if names is not None
        else sorted(p.name for p in root.iterdir() if (p / "meta.json").exists())
    )
    if not wanted:
        raise SceneFormatError(
            "no scene folders (each needs meta.json, layout.json, versions.jsonl)", path=str(root)
        )
    return {n: load_scene(root / n) for n in wanted}


def write_scene(folder: Path, layout: SceneLayout, versions: Sequence[SceneModel], meta: SceneMeta) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "layout.json").write_text(layout.model_dump_json(indent=1) + "\n")
    (folder / "versions.jsonl").write_text("".join(v.model_dump_json() + "\n" for v in versions))
    (folder / "meta.json").write_text(meta.model_dump_json(indent=1) + "\n")
