"""Compact Scene Model serialization for the LLM, under a token budget.

Selective mode (default) ranks objects by relevance to the request: the grounded object(s), ids
named in the utterance, objects of the classes the utterance mentions, recently mentioned objects,
then objects near those; a header always carries the version, the bounds, the robot pose, the
per-label counts and the named places, so the model knows every class even when it sees few rows.
Whole-map mode lists every active object (the comparison the paper reports).

Nothing is dropped silently: when the must-include objects (grounded, named, mentioned) or, in
whole-map mode, all objects do not fit, ``overflow`` is set and the text says how many were left out.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scene_model import SceneModel, SceneObject

from ._grounding import GroundedReference
from ._linking import LabelIndex

CHARS_PER_TOKEN = 3.6  # a conservative average for this compact English + numbers format


def estimate_tokens(text: str) -> int:
    return math.ceil(len(text) / CHARS_PER_TOKEN)


class SceneContext(BaseModel):
    model_config = ConfigDict(frozen=True)

    text: str
    object_ids: tuple[int, ...] = Field(description="objects serialized, in the order given")
    tokens: int = Field(description="estimated tokens of ``text``")
    overflow: bool = Field(description="objects that should have been included did not fit")
    omitted: int = Field(default=0, description="objects left out because of the budget")
    mode: str = "selective"


def object_line(o: SceneObject) -> str:
    c, s = o.centroid, o.aabb.size
    q = "-" if o.quality.psnr_db is None else f"{o.quality.psnr_db:.1f}"
    alt = [c_.label for c_ in o.candidate_labels if c_.label != o.label and c_.confidence >= 0.2][:2]
    alt_s = f" alt={'/'.join(alt)}" if alt else ""
    return (
        f"{o.id} {o.label} ({o.label_confidence:.2f}) at {c[0]:.2f},{c[1]:.2f},{c[2]:.2f} "
        f"size {s[0]:.2f}x{s[1]:.2f}x{s[2]:.2f} psnr {q} cov {o.coverage:.2f}{alt_s}"
    )


def header(scene: SceneModel, places: Sequence[str]) -> str:
    b = scene.bounds.aabb
    counts = Counter(o.label for o in scene.active_objects)
    labels = ", ".join(f"{k}:{v}" for k, v in sorted(counts.items()))
    robot = "unknown"
    if scene.robot is not None:
        p = scene.robot.position
        robot = f"{p[0]:.2f},{p[1]:.2f} yaw {scene.robot.yaw:.2f}"
    lines = [
        f"scene version {scene.version}; map x {b.min[0]:.1f}..{b.max[0]:.1f}, y {b.min[1]:.1f}..{b.max[1]:.1f}, "
        f"floor z {scene.bounds.floor_z:.2f}; robot at {robot}",
        f"{len(scene.active_objects)} active objects by label: {labels or 'none'}",
    ]
    if places:
        lines.append("named places: " + ", ".join(places))
    return "\n".join(lines)


def _relevance(
    scene: SceneModel,
    text: str,
    grounded: GroundedReference,
    history_ids: Sequence[int],
    index: LabelIndex,
) -> tuple[dict[int, float], set[int]]:
    """Score per object id, and the ids that must be included (grounded / named / mentioned)."""
    score: dict[int, float] = {}
    must: set[int] = set()
    active = {o.id: o for o in scene.active_objects}

    def bump(oid: int, s: float, required: bool = False) -> None:
        if oid in active:
            score[oid] = max(score.get(oid, 0.0), s)
            if required:
                must.add(oid)

    for oid in grounded.object_ids:
        bump(oid, 100.0, True)
    for m in re.finditer(r"\b(\d+)\b", text):
        bump(int(m.group(1)), 90.0, True)
    toks = text.split()
    for i in range(len(toks)):
        hit = index.match(" ".join(toks[i : i + 3]))
        if hit is not None:
            for o in index.objects(hit[0]):
                bump(o.id, 60.0, True)
    for k, oid in enumerate(reversed(list(history_ids))):
        bump(oid, 50.0 - 5.0 * k)
    anchors = [active[i].centroid for i in list(score)[:10] if i in active]
    if grounded.point is not None:
        anchors.append(grounded.point)
    if scene.robot is not None:
        anchors.append(scene.robot.position)
    if anchors:
        objs = list(active.values())
        cents = np.array([o.centroid for o in objs])  # [N, 3] map frame
        d = np.linalg.norm(cents[:, None, :] - np.array(anchors)[None, :, :], axis=2).min(axis=1)  # [N]
        near = np.maximum(0.0, 20.0 - 4.0 * d)
        for o, v in zip(objs, near.tolist(), strict=True):
            if o.id not in score and v > 0.0:
                score[o.id] = v
    return score, must


def serialize_scene(
    scene: SceneModel,
    *,
    text: str,
    grounded: GroundedReference,
    history_ids: Sequence[int] = (),
    index: LabelIndex | None = None,
    places: Sequence[str] = (),
    budget_tokens: int = 1800,
    max_objects: int = 40,
    whole_map: bool = False,
) -> SceneContext:
    """The scene as compact text under ``budget_tokens`` (see the module docstring)."""
    idx = index if index is not None else LabelIndex(scene)
    active = scene.active_objects
    head = header(scene, places)
    used = estimate_tokens(head) + 8
    if whole_map:
        order = sorted(active, key=lambda o: o.id)
        must = {o.id for o in order}
        limit = len(order)
    else:
        score, must = _relevance(scene, text, grounded, history_ids, idx)
        by_id = {o.id: o for o in active}
        order = [by_id[i] for i, _s in sorted(score.items(), key=lambda kv: (-kv[1], kv[0]))]
        limit = max(max_objects, len(must))
    lines: list[str] = []
    ids: list[int] = []
    omitted_must = 0
    full = False
    for o in order:
        if full:
            omitted_must += o.id in must
            continue
        line = object_line(o)
        cost = estimate_tokens(line) + 1
        if used + cost > budget_tokens:
            omitted_must += o.id in must
            full = used > budget_tokens - 24  # no line fits any more
            continue
        lines.append(line)
        ids.append(o.id)
        used += cost
        full = len(ids) >= limit
    omitted = len(active) - len(ids)
    overflow = omitted_must > 0
    parts = [head, "objects (id label (confidence) at x,y,z size dx x dy x dz psnr dB cov):", *lines]
    if overflow:
        parts.append(f"[context overflow: {omitted_must} relevant objects did not fit the budget]")
    elif omitted:
        parts.append(f"[{omitted} less relevant objects not listed]")
    out = "\n".join(parts)
    return SceneContext(
        text=out,
        object_ids=tuple(ids),
        tokens=estimate_tokens(out),
        overflow=overflow,
        omitted=omitted,
        mode="whole_map" if whole_map else "selective",
    )
