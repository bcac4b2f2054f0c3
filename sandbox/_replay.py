"""Temporal replay (a reference at version v, the map changes, the action at v' > v) under the
``frozen`` / ``latest`` / ``causal`` conditions, and referring expressions against the online Scene
Model and against the ground-truth object list."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from eval_corpus import EvalScene, box_iou
from eval_corpus._cases import Episode, History, HistoryTurn, NoGrounding, ReferringCase
from scene_model import (
    LabelCandidate,
    MemoryKind,
    MemoryRecordIn,
    ObjectQuality,
    ResolveMode,
    SceneBounds,
    SceneModel,
    SceneObject,
    named_color,
    open_store,
    with_attributes,
)
from scene_model._attributes import linear_to_srgb

from ._agents import Agent
from ._score import Goal, normalize
from ._world import Applied, CachedStore, ReplayStore, SceneBank, World

CONDITIONS: tuple[ResolveMode, ...] = (ResolveMode.FROZEN, ResolveMode.LATEST, ResolveMode.CAUSAL)


@dataclass
class EpisodeOutcome:
    id: str
    scene: str
    event: str
    mode: str
    condition: str
    success: bool
    redirect: bool
    silent_wrong: bool
    warned: bool
    acted_ids: list[int]
    correct_ids: list[int]
    decisions: list[dict[str, Any] | None] = field(default_factory=list)
    detail: str = ""


def _acted(
    world: World, applied: Applied, decision: dict[str, Any] | None, before: Any, after: Any
) -> list[int]:
    """The objects the executed action ended up on (after any resolution)."""
    new = after.released[len(before.released) :]
    if new:
        return sorted({i for g in new for i in g.target_ids})
    if decision is None or not applied.ok:
        return []
    n = normalize(decision)
    if n.kind != "tool_call":
        return []
    if after.look_at_object is not None and after.look_at_object != before.look_at_object:
        return [after.look_at_object]
    if n.name == "highlight_objects":
        return sorted(set(after.highlights) - set(before.highlights)) or sorted(after.highlights)
    for k in ("object_id", "target_id"):
        v = n.arguments.get(k)
        if isinstance(v, int):
            redirected = dict(applied.redirects)
            return [redirected.get(v, v)]
    return []


def run_episode(ep: Episode, condition: ResolveMode, agent: Agent, bank: SceneBank) -> EpisodeOutcome:
    scene = bank.scenes[ep.scene]
    first, last = ep.steps[0], ep.steps[-1]
    base = bank.shared(ep.scene, scene.latest.version)
    store = ReplayStore(base, condition, reference_version=first.scene_version, now=first.scene_version)
    world = World(store, scene, first.scene_version, embeddings=bank.embeddings, revalidate=bank.revalidate)
    decisions: list[dict[str, Any] | None] = []
    r0 = agent.decide(first.utterance, first.grounding, History(), first.scene_version, world)
    decisions.append(r0.decision)
    if r0.decision is not None and r0.failure is None:
        world.apply(r0.decision)
    turns = []
    if r0.decision is not None:
        turns.append(
            HistoryTurn(
                utterance=first.utterance,
                grounding=first.grounding,
                scene_version=first.scene_version,
                decision=r0.decision,
            )
        )
    store.now = last.scene_version  # the map changes
    hist = History(turns=turns)
    r1 = agent.decide(last.utterance, last.grounding, hist, first.scene_version, world)
    decisions.append(r1.decision)
    before = world.state()
    applied = (
        world.apply(r1.decision)
        if (r1.decision is not None and r1.failure is None)
        else Applied(ok=False, error=r1.failure)
    )
    after = world.state()
    kind = normalize(r1.decision).kind if r1.decision else "none"
    warned = applied.warned or kind in ("clarify", "refuse") or (applied.error is not None and kind != "none")
    acted = _acted(world, applied, r1.decision, before, after)
    correct = list(ep.correct_ids)
    # a goal released to the right id but planned on where the object was (a moved object, a merged
    # fragment's old box) sends the robot to the wrong place
    stale = _stale_goals(after.released[len(before.released) :], scene.at(last.scene_version))
    if correct:
        success = bool(acted) and set(acted) <= set(correct) and not stale
        success = success or (ep.ask_ok and not acted and warned)  # confirming again is right too
    else:
        success = not acted and warned
    redirect = success and bool(acted) and ep.object_id not in acted and ep.event == "merge"
    silent = bool(acted) and (not set(acted) <= set(correct) or bool(stale)) and not warned
    return EpisodeOutcome(
        id=ep.id,
        scene=ep.scene,
        event=ep.event,
        mode=ep.mode,
        condition=condition.value,
        success=success,
        redirect=redirect,
        silent_wrong=silent,
        warned=warned,
        acted_ids=acted,
        correct_ids=correct,
        decisions=decisions,
        detail=(f"stale goal: {stale[0]}; " if stale else "") + applied.message[:200],
    )


REACH_M = 1.6  # a goal serving an object lies this close to its box (standoff 1.2 m, and slack)


def _stale_goals(released: list[Goal], model: SceneModel) -> list[str]:
    """Released goals whose last waypoint is farther than ``REACH_M`` from every target's box in the
    map of the action (what the robot would drive to, judged against where the object is now)."""
    out = []
    for g in released:
        boxes = [o.aabb for i in g.target_ids if (o := model.object(i)) is not None]
        if not g.points or not boxes:
            continue
        x, y = g.points[-1][0], g.points[-1][1]
        gap = min(
            math.hypot(max(b.min[0] - x, 0.0, x - b.max[0]), max(b.min[1] - y, 0.0, y - b.max[1]))
            for b in boxes
        )
        if gap > REACH_M:
            out.append(f"waypoint ({x:.2f}, {y:.2f}) is {gap:.1f} m from its target")
    return out


# -- referring -----------------------------------------------------------------------------------
@dataclass
class ReferringOutcome:
    id: str
    scene: str
    expression_kind: str
    condition: str
    predicted_id: int | None
    predicted_gt: int | None
    target_gt: int
    id_correct: bool
    iou: float
    decision: dict[str, Any] | None = None


def gt_scene_model(scene: EvalScene) -> SceneModel:
    """The ground-truth object list as a Scene Model (full boxes, true labels, ids = ground-truth ids)."""
    objs = []
    for o in scene.layout.objects:
        box = o.aabb()
        objs.append(
            SceneObject(
                id=o.id,
                label=o.label,
                label_confidence=1.0,
                candidate_labels=(LabelCandidate(label=o.label, confidence=1.0),)[:0],
                centroid=box.center,
                aabb=box,
                obb=o.obb(),
                coverage=1.0,
                quality=ObjectQuality(psnr_db=30.0, views=10, pixels=10_000, last_observed=1.0),
                first_seen=0.0,
                last_seen=1.0,
            )
        )
    model = SceneModel(
        scene_id="default",
        version=1,
        timestamp=1.0,
        bounds=SceneBounds(aabb=scene.layout.room, floor_z=scene.layout.floor_z),
        robot=scene.latest.robot,
        objects=tuple(objs),
    )
    # the layouts' colour names are the ground-truth colour; size and support are measured from the boxes
    colors = {
        o.id: named_color(o.attributes["color"], tuple(linear_to_srgb(c) for c in o.color))
        for o in scene.layout.objects
        if o.attributes.get("color")
    }
    return with_attributes(model, colors)


def _predicted(decision: dict[str, Any] | None) -> int | None:
    if decision is None:
        return None
    n = normalize(decision)
    if n.kind == "clarify":
        return None
    for k in ("object_ids", "target_ids"):
        v = n.arguments.get(k)
        if isinstance(v, list) and len(v) == 1 and isinstance(v[0], int):
            return v[0]
    for k in ("object_id", "target_id"):
        v = n.arguments.get(k)
        if isinstance(v, int):
            return v
    return None


class GroundTruthBank:
    """One read-only store per scene holding the ground-truth object list (version 1)."""

    def __init__(self, bank: SceneBank) -> None:
        self.bank = bank
        self._stores: dict[str, CachedStore] = {}

    def store(self, scene: str) -> CachedStore:
        if scene not in self._stores:
            path = self.bank.workdir / f"gt-{scene}.db"
            if not path.exists():
                st = open_store(f"sqlite:///{path}")
                st.publish(gt_scene_model(self.bank.scenes[scene]))
                for place in self.bank.scenes[scene].layout.places:  # the same named places as online
                    st.remember(
                        MemoryRecordIn(
                            kind=MemoryKind.PLACE,
                            text=f"the {place.name}",
                            name=place.name,
                            point=place.point,
                            scene_version=1,
                        )
                    )
                st.close()
            self._stores[scene] = CachedStore(open_store(f"sqlite:///{path}"))
        return self._stores[scene]


def run_referring(
    ref: ReferringCase, condition: str, agent: Agent, bank: SceneBank, gt: GroundTruthBank
) -> ReferringOutcome:
    scene = bank.scenes[ref.scene]
    target = next(o for o in scene.layout.objects if o.id == ref.target_gt_id)
    if condition == "ground_truth":
        world = World(gt.store(ref.scene), scene, 1, embeddings=bank.embeddings)
        version = 1
    else:
        version = scene.latest.version
        world = World(bank.shared(ref.scene, version), scene, version, embeddings=bank.embeddings)
    reply = agent.decide(ref.utterance, NoGrounding(), History(), version, world)
    pred = _predicted(reply.decision) if reply.failure is None else None
    iou, pred_gt = 0.0, None
    if pred is not None:
        if condition == "ground_truth":
            pred_gt = pred
            hit = next((o for o in scene.layout.objects if o.id == pred), None)
            iou = box_iou(hit.aabb(), target.aabb()) if hit else 0.0
        else:
            pred_gt = scene.gt_of.get(pred)
            obj = scene.latest.object(pred)
            iou = box_iou(obj.aabb, target.aabb()) if obj else 0.0
    return ReferringOutcome(
        id=ref.id,
        scene=ref.scene,
        expression_kind=ref.kind,
        condition=condition,
        predicted_id=pred,
        predicted_gt=pred_gt,
        target_gt=ref.target_gt_id,
        id_correct=pred_gt == ref.target_gt_id,
        iou=round(iou, 4),
        decision=reply.decision,
    )
