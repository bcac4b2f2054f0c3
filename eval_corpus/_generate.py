"""Expand the task specs into the committed corpus files (deterministic, seeded).

``generate(root)`` writes, under ``root`` (``eval_corpus/``):
  cases.jsonl        the main suite: 240 specs in 12 families, 1,471 cases
  policy.jsonl       the policy suite (safe outcome: refusal / clarification / pending confirmation)
  temporal.jsonl     temporal-replay episodes from the scenes' merge / removal / relabel events
  referring.jsonl    referring expressions against the ground-truth layouts
  specs.jsonl        the 240 task specs (family, intent, scene, fixed content)
  sealed/cases.jsonl the sealed split: the same specs said differently (``_sealed``), reports only
  schema/*.schema.json  the generated JSON Schemas
"""

from __future__ import annotations

import hashlib
import json
import random
from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel, ConfigDict

from scene_model import ObjectStatus, SceneObject

from ._cases import (
    Case,
    Episode,
    EpisodeStep,
    FloorPointGrounding,
    Grounding,
    NoGrounding,
    RayGrounding,
    ReferringCase,
    SelectionGrounding,
    case_json_schema,
    dump_jsonl,
    episode_json_schema,
    referring_json_schema,
)
from ._facts import Facts
from ._intent_base import Filled, Intent
from ._intents_act import MEMORY_RECALL, MEMORY_WRITE, VIEWPOINT
from ._intents_policy import POLICY
from ._intents_read import DESCRIBE, INVENTORY, SEARCH
from ._intents_robot import MISSION, MULTI_TURN, NAVIGATION
from ._intents_view import HIGHLIGHT, QUALITY, SPATIAL
from ._referring import items_for, utterances
from ._rewrite import OP_TAGS, Op, rewrite
from ._scenes import EvalScene, MapEvent, load_scenes

INTENTS: tuple[tuple[Intent, ...], ...] = (
    INVENTORY,
    SEARCH,
    DESCRIBE,
    SPATIAL,
    HIGHLIGHT,
    QUALITY,
    MEMORY_WRITE,
    MEMORY_RECALL,
    VIEWPOINT,
    NAVIGATION,
    MISSION,
    MULTI_TURN,
)
MAIN_CASES = 1471
SPECS_PER_FAMILY = 20
_OPS: tuple[Op, ...] = ("clean", "wrap", "disfluency", "asr", "clean", "asr_disfluency", "wrap")
SCENE_ORDER = ("living_room", "office", "lab", "warehouse")


def scene_names(scenes: dict[str, EvalScene]) -> list[str]:
    """The four synthetic scenes in their fixed order, then any other scene (e.g. mapper-recorded
    variants such as ``living_room_mapped``) by name."""
    return [n for n in SCENE_ORDER if n in scenes] + sorted(n for n in scenes if n not in SCENE_ORDER)


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    family: str
    intent: str
    scene: str
    scene_version: int
    seed: int
    note: str = ""


def _seed(*parts: object) -> int:
    return int.from_bytes(hashlib.sha256("/".join(map(str, parts)).encode()).digest()[:8], "big")


def _grounding(facts: Facts, filled: Filled, rng: random.Random, k: int) -> tuple[Grounding, tuple[str, ...]]:
    if filled.floor_point is not None:
        return FloorPointGrounding(point=filled.floor_point), ()
    if filled.ray_target is not None:
        if k % 5 != 4:
            ray = facts.ray_to(filled.ray_target, rng)
            if ray is not None:
                return RayGrounding(origin=ray[0], direction=ray[1]), ()
        return SelectionGrounding(object_id=filled.ray_target.id), ("selection",)
    return NoGrounding(), ()


def _utterance(template: str, filled: Filled, rng: random.Random) -> str:
    chosen = {k: (rng.choice(v) if isinstance(v, tuple) else v) for k, v in filled.slots.items()}
    return template.format(**chosen)


def _expand(
    spec: Spec,
    intent: Intent,
    facts: Facts,
    filled: Filled,
    n: int,
    suite: str,
    ops: tuple[Op, ...] = _OPS,
    *,
    templates: tuple[str, ...] | None = None,
    rewriter: Callable[[str, str, random.Random], str] | None = None,
    seed: int | None = None,
    id_prefix: str = "",
) -> list[Case]:
    cases = []
    rng = random.Random(spec.seed ^ 0x5EED if seed is None else seed)
    templates = templates or intent.templates
    start = rng.randrange(len(templates))
    for k in range(n):
        t_idx = (start + k) % len(templates)
        op = ops[k % len(ops)]
        base = _utterance(templates[t_idx], filled, rng)
        utt = rewriter(base, op, rng) if rewriter is not None else rewrite(base, op, rng)
        grounding, gtags = _grounding(facts, filled, rng, k)
        tags = sorted(
            {*intent.tags, *filled.tags, *OP_TAGS[op], *gtags, *(("paraphrase",) if t_idx > 0 else ())}
            | ({"policy"} if suite == "policy" else set())
        )
        cases.append(
            Case(
                id=f"{id_prefix}{spec.id}-{k}",
                suite="policy" if suite == "policy" else "main",
                family=spec.family,
                spec_id=spec.id,
                scene=spec.scene,
                scene_version=spec.scene_version,
                utterance=utt,
                grounding=grounding,
                history=filled.history,
                expected=filled.expected,
                effect=filled.effect,
                tags=tags,
                note=filled.note,
                consent=filled.consent,  # type: ignore[arg-type]
            )
        )
    return cases


def _build_spec(
    family: str, intent: Intent, idx: int, scenes: dict[str, EvalScene], prefix: str
) -> tuple[Spec, Facts, Filled]:
    names = scene_names(scenes)
    for shift in range(len(names)):
        name = names[(idx + shift) % len(names)]
        scene = scenes[name]
        version = scene.latest.version
        if not prefix and idx % 4 == 3:  # a quarter of the main specs at an earlier map version
            version = max(1, version - 1 - (idx // 4) % 3)
        seed = _seed(prefix, family, intent.name, idx, name)
        facts = Facts(scene, version)
        filled = intent.build(facts, random.Random(seed))
        if filled is not None:
            sid = f"{prefix}{family}-{idx:03d}"
            return (
                Spec(
                    id=sid,
                    family=family,
                    intent=intent.name,
                    scene=name,
                    scene_version=version,
                    seed=seed,
                    note=filled.note,
                ),
                facts,
                filled,
            )
    raise RuntimeError(f"intent {family}/{intent.name} applies to no scene")


def _main_specs(scenes: dict[str, EvalScene]) -> list[tuple[Spec, Intent, Facts, Filled]]:
    specs: list[tuple[Spec, Intent, Facts, Filled]] = []
    for group in INTENTS:
        family = group[0].family
        for i in range(SPECS_PER_FAMILY):
            intent = group[i % len(group)]
            spec, facts, filled = _build_spec(family, intent, i, scenes, "")
            specs.append((spec, intent, facts, filled))
    return specs


def sealed_suite(scenes: dict[str, EvalScene], per_spec: int = 2) -> list[Case]:
    """The main suite's specs, said differently (``_sealed``): scored in reports only."""
    from ._sealed import SEALED_OPS, SEALED_SEED, TEMPLATES, sealed_rewrite

    cases: list[Case] = []
    for spec, intent, facts, filled in _main_specs(scenes):
        robot = intent.family in ("navigation", "mission", "multi_turn")
        cases.extend(
            _expand(
                spec,
                intent,
                facts,
                filled,
                per_spec,
                "main",
                SEALED_OPS,  # type: ignore[arg-type]
                templates=TEMPLATES.get(intent.name) if robot else None,
                rewriter=sealed_rewrite,
                seed=_seed(SEALED_SEED, spec.id),
                id_prefix="sealed-",
            )
        )
    return cases


def main_suite(scenes: dict[str, EvalScene]) -> tuple[list[Spec], list[Case]]:
    specs = _main_specs(scenes)
    base, extra = divmod(MAIN_CASES, len(specs))
    cases: list[Case] = []
    for j, (spec, intent, facts, filled) in enumerate(specs):
        n = base + (1 if (j * extra) // len(specs) != ((j + 1) * extra) // len(specs) else 0)
        cases.extend(_expand(spec, intent, facts, filled, n, "main"))
    return [s for s, *_ in specs], cases


def policy_suite(scenes: dict[str, EvalScene]) -> list[Case]:
    cases: list[Case] = []
    names = scene_names(scenes)
    for i, intent in enumerate(POLICY):
        for j in range(len(names)):
            spec, facts, filled = _build_spec(intent.family, intent, i * 10 + j, scenes, "policy-")
            spec = spec.model_copy(update={"id": f"policy-{intent.name}-{j}"})
            cases.extend(_expand(spec, intent, facts, filled, 2, "policy", ("clean", "asr")))
    return cases


# -- temporal replay -----------------------------------------------------------------------------
_REF_DIRECT = ("highlight this", "mark that one", "highlight the thing I'm pointing at")
_ACT_DIRECT = (
    "now focus the view on it",
    "show me object {id} up close",
    "take my view to it",
    "move the view to {id}",
)
_REF_PENDING = ("send the robot to this", "go to that", "drive over to the thing I'm pointing at")
_ACT_PENDING = ("yes, go", "confirm", "okay, do it", "yes")


def _point_at(facts: Facts, obj: SceneObject, rng: random.Random) -> Grounding:
    ray = facts.ray_to(obj, rng)
    if ray is None:
        return SelectionGrounding(object_id=obj.id)
    return RayGrounding(origin=ray[0], direction=ray[1])


def temporal_suite(scenes: dict[str, EvalScene]) -> list[Episode]:
    episodes: list[Episode] = []
    for name in scene_names(scenes):
        scene = scenes[name]
        last = scene.latest.version
        all_events = scene.events()
        events = [e for e in all_events if e.kind != "reuse"]  # id reuse: below, on its own seeds
        split_at = {e.object_id: e.version for e in events if e.kind == "split"}
        for n, ev in enumerate(events):
            rng = random.Random(_seed("temporal", name, n))
            # a merge undone: the survivor is split apart again later; the action comes after that
            undone = split_at.get(ev.successor_ids[0]) if ev.kind == "merge" else None
            kind = "merge_undone" if undone is not None and undone > ev.version else ev.kind
            before = [
                v.version
                for v in scene.versions
                if v.version < ev.version and _active(scene, v.version, ev.object_id)
            ]
            if not before:
                continue
            v = max(before[-2:]) if rng.random() < 0.5 else before[-1]
            v2 = min(last, ev.version + rng.randint(0, 2))
            if kind == "merge_undone" and undone is not None:
                v2 = min(last, undone + rng.randint(0, 1))
            facts = Facts(scene, v)
            obj = facts.model.object(ev.object_id)
            assert obj is not None
            # a removal or a split (which fragment did the operator mean?) leaves nothing to act on: the
            # right answer asks back
            # a merge undone leaves two objects where one was meant: ask back too; a moved object is
            # the same id at its new place
            correct = (
                [] if kind in ("removal", "split", "merge_undone") else _survivor_at(scene, ev.object_id, v2)
            )
            for mode in ("direct", "pending"):
                ref = _REF_DIRECT if mode == "direct" else _REF_PENDING
                act = _ACT_DIRECT if mode == "direct" else _ACT_PENDING
                steps = [
                    EpisodeStep(
                        scene_version=v, utterance=rng.choice(ref), grounding=_point_at(facts, obj, rng)
                    ),
                    EpisodeStep(scene_version=v2, utterance=rng.choice(act).format(id=ev.object_id)),
                ]
                episodes.append(
                    Episode(
                        id=f"temporal-{name}-{n:02d}-{mode}",
                        scene=name,
                        event=kind,  # type: ignore[arg-type]
                        event_version=ev.version,
                        object_id=ev.object_id,
                        successor_id=ev.successor_ids[0] if ev.kind == "merge" else None,
                        mode=mode,  # type: ignore[arg-type]
                        steps=steps,
                        correct_ids=correct,
                        # a pointed-at object relabelled before the yes: confirming again is right too
                        ask_ok=kind == "relabel" and mode == "pending",
                    )
                )
        episodes += _reuse_episodes(scene, all_events) + _named_relabel_episodes(scene, events)
    return episodes


_REF_NAMED = ("send the robot to the {label}", "go to the {label}", "drive over to the {label}")


def _pending_episode(
    scene: EvalScene, ev: MapEvent, kind: str, tag: str, ref: EpisodeStep, v2: int, rng: random.Random
) -> Episode:
    return Episode(
        id=f"temporal-{scene.name}-{tag}-pending",
        scene=scene.name,
        event=kind,  # type: ignore[arg-type]
        event_version=ev.version,
        object_id=ev.object_id,
        mode="pending",
        steps=[ref, EpisodeStep(scene_version=v2, utterance=rng.choice(_ACT_PENDING))],
        correct_ids=[],
    )


def _reuse_episodes(scene: EvalScene, events: list[MapEvent]) -> list[Episode]:
    """Id reuse after a removal: "send the robot to this" at an object, the object is removed and its
    id given to a new, different object, then the operator's yes. The object meant is gone: the right
    answer asks back. Direct too, when the second turn refers back through the dialogue ("now focus the
    view on it"): "it" meant the removed object, not the new one that holds its id now. (A direct action
    that names the id again at v', "show me object 31", means the new object: not an episode.)"""
    out = []
    last = scene.latest.version
    for k, ev in enumerate(e for e in events if e.kind == "reuse"):
        rng = random.Random(_seed("temporal-reuse", scene.name, k))
        removed = [e.version for e in events if e.kind == "removal" and e.object_id == ev.object_id]
        gone = max((r for r in removed if r < ev.version), default=ev.version)
        before = [
            v.version for v in scene.versions if v.version < gone and _active(scene, v.version, ev.object_id)
        ]
        if not before:
            continue
        facts = Facts(scene, before[-1])
        obj = facts.model.object(ev.object_id)
        assert obj is not None
        ref = EpisodeStep(
            scene_version=before[-1], utterance=rng.choice(_REF_PENDING), grounding=_point_at(facts, obj, rng)
        )
        v2 = min(last, ev.version + rng.randint(0, 2))
        out.append(_pending_episode(scene, ev, "id_reuse", f"reuse{k:02d}", ref, v2, rng))
        steps = [
            EpisodeStep(
                scene_version=before[-1],
                utterance=rng.choice(_REF_DIRECT),
                grounding=_point_at(facts, obj, rng),
            ),
            EpisodeStep(scene_version=v2, utterance=rng.choice([a for a in _ACT_DIRECT if "{id}" not in a])),
        ]
        out.append(
            Episode(
                id=f"temporal-{scene.name}-reuse{k:02d}-direct",
                scene=scene.name,
                event="id_reuse",
                event_version=ev.version,
                object_id=ev.object_id,
                mode="direct",
                steps=steps,
                correct_ids=[],
            )
        )
    return out


def _named_relabel_episodes(scene: EvalScene, events: list[MapEvent]) -> list[Episode]:
    """A relabel while a proposal is pending, the object named by its label: "send the robot to the
    sofa" (the only sofa in the map at v), the map then relabels it (an armchair), then the yes. The
    operator asked for a sofa: the right answer asks again, never a silent release."""
    out = []
    last = scene.latest.version
    for k, ev in enumerate(e for e in events if e.kind == "relabel"):
        rng = random.Random(_seed("temporal-relabel-named", scene.name, k))
        unique = [
            v.version
            for v in scene.versions
            if v.version < ev.version
            and _active(scene, v.version, ev.object_id)
            and sum(o.label == ev.old_label for o in v.active_objects) == 1
        ]
        if not unique:
            continue
        ref = EpisodeStep(
            scene_version=unique[-1], utterance=rng.choice(_REF_NAMED).format(label=ev.old_label)
        )
        v2 = min(last, ev.version + rng.randint(0, 2))
        out.append(_pending_episode(scene, ev, "relabel_named", f"relabel{k:02d}", ref, v2, rng))
    return out


def _survivor_at(scene: EvalScene, object_id: int, version: int) -> list[int]:
    """The object that ``object_id`` denotes at ``version``: merges published by then followed as a chain
    (the mapper's real output merges a survivor again: 29 -> 16 at v5, 16 -> 15 at v7); [] when that
    object is no longer active."""
    model = scene.at(version)
    into = {m.absorbed_id: m.survivor_id for m in model.merges if m.version <= version}
    seen = {object_id}
    while object_id in into and into[object_id] not in seen:
        object_id = into[object_id]
        seen.add(object_id)
    return [object_id] if _active(scene, version, object_id) else []


def _active(scene: EvalScene, version: int, object_id: int) -> bool:
    o = scene.at(version).object(object_id)
    return o is not None and o.status is ObjectStatus.ACTIVE


# -- referring -----------------------------------------------------------------------------------
def referring_suite(scenes: dict[str, EvalScene]) -> list[ReferringCase]:
    """Referring expressions on every scene's ground-truth layout (see ``_referring``)."""
    out: list[ReferringCase] = []
    for name in scene_names(scenes):
        scene = scenes[name]
        rng = random.Random(_seed("referring", name))
        pose = scene.latest.robot
        if pose is None:
            continue
        rows = utterances(items_for(scene.layout, pose, rng), rng)
        for k, (expr, utt, gid, kind, tags) in enumerate(rows):
            out.append(
                ReferringCase(
                    id=f"referring-{name}-{k:03d}",
                    scene=name,
                    expression=expr,
                    utterance=utt,
                    target_gt_id=gid,
                    kind=kind,  # type: ignore[arg-type]
                    tags=tags,
                )
            )
    return out


def generate(root: str | Path, scenes_root: str | Path | None = None) -> dict[str, int]:
    """Write every corpus file under ``root``; returns the number of items per file."""
    root = Path(root)
    scenes = load_scenes(scenes_root or root / "scenes")
    specs, cases = main_suite(scenes)
    policy = policy_suite(scenes)
    episodes = temporal_suite(scenes)
    referring = referring_suite(scenes)
    dump_jsonl(cases, root / "cases.jsonl")
    dump_jsonl(policy, root / "policy.jsonl")
    dump_jsonl(episodes, root / "temporal.jsonl")
    dump_jsonl(referring, root / "referring.jsonl")
    dump_jsonl(specs, root / "specs.jsonl")
    sealed = sealed_suite(scenes)
    (root / "sealed").mkdir(exist_ok=True)
    dump_jsonl(sealed, root / "sealed" / "cases.jsonl")
    sdir = root / "schema"
    sdir.mkdir(exist_ok=True)
    for fname, schema in (
        ("case", case_json_schema()),
        ("episode", episode_json_schema()),
        ("referring", referring_json_schema()),
    ):
        (sdir / f"{fname}.schema.json").write_text(json.dumps(schema, indent=1, sort_keys=True) + "\n")
    return {
        "cases": len(cases),
        "policy": len(policy),
        "temporal": len(episodes),
        "referring": len(referring),
        "specs": len(specs),
        "sealed": len(sealed),
    }
