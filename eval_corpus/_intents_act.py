"""Intents of the acting families: memory write / recall, viewpoint, navigation, missions, multi-turn."""

from __future__ import annotations

import random

from ._cases import ArgSpec, ExpectedEffect, History, HistoryTurn, MemorySeed, MissionSeed, ProposalSpec
from ._expect import call, clarify, confirm, mission, no_call, num, oid, point, s, text, tool_decision
from ._facts import Facts
from ._intent_base import Filled, Intent, id_ref, pick, ref_phrases

_NOTES = (
    ("is broken", ("broken",)),
    ("needs cleaning", ("clean",)),
    ("belongs to Anna", ("anna",)),
    ("must not be moved", ("moved", "move")),
    ("was checked today", ("checked",)),
    ("has a loose leg", ("loose", "leg")),
)
_AREAS = ("parking spot", "staging area", "safe corner", "waiting point", "drop zone", "meeting point")


def _note(rng: random.Random) -> tuple[str, tuple[str, ...]]:
    return rng.choice(_NOTES)


# -- memory write ----------------------------------------------------------------------------------
def _mw_object(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    note, kws = _note(rng)
    return Filled(
        {"obj": ref_phrases(obj), "note": note},
        [call("remember", text=text(*kws), object_id=oid(f, obj))],
        ExpectedEffect(memory_added=1, memory_object=f.ids(obj), memory_keywords=list(kws)),
    )


def _mw_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    note, kws = _note(rng)
    return Filled(
        {"note": note},
        [call("remember", text=text(*kws), object_id=oid(f, obj))],
        ExpectedEffect(memory_added=1, memory_object=f.ids(obj), memory_keywords=list(kws)),
        ray_target=obj,
        tags=("deixis",),
    )


def _mw_place(f: Facts, rng: random.Random) -> Filled | None:
    p = f.free_floor_point(rng)
    name = rng.choice(_AREAS)
    return Filled(
        {"area": name},
        [call("remember", text=text(), point=point(p), place=s(name))],
        ExpectedEffect(memory_added=1, memory_place=name),
        floor_point=p,
        tags=("floor_point",),
    )


def _mw_forget(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    note, _ = _note(rng)
    hist = History(memory=[MemorySeed(kind="object", text=f"{obj.label} {note}", object_id=obj.id)])
    return Filled(
        {"obj": ref_phrases(obj)},
        [call("forget", object_id=oid(f, obj))],
        ExpectedEffect(memory_removed=1),
        history=hist,
        tags=("history",),
    )


def _mw_missing(f: Facts, rng: random.Random) -> Filled | None:
    return Filled({}, [clarify()], tags=("clarify",), note="no content and no grounding")


MEMORY_WRITE = (
    Intent(
        "memory_write",
        "object_note",
        (
            "remember that {obj} {note}",
            "make a note: {obj} {note}",
            "note that {obj} {note}",
            "please write down that {obj} {note}",
            "keep in mind {obj} {note}",
        ),
        _mw_object,
    ),
    Intent(
        "memory_write",
        "ray_note",
        (
            "remember that this one {note}",
            "note that this {note}",
            "make a note that the thing I'm pointing at {note}",
            "write down: this {note}",
            "keep in mind that this {note}",
        ),
        _mw_ray,
    ),
    Intent(
        "memory_write",
        "name_place",
        (
            "call this spot the {area}",
            "remember this point as the {area}",
            "mark here as the {area}",
            "save this location as the {area}",
            "this place is the {area}, remember it",
        ),
        _mw_place,
    ),
    Intent(
        "memory_write",
        "forget",
        (
            "forget what you noted about {obj}",
            "delete the note on {obj}",
            "remove your memory of {obj}",
            "drop the annotation for {obj}",
            "erase what I told you about {obj}",
        ),
        _mw_forget,
    ),
    Intent(
        "memory_write",
        "missing_content",
        (
            "remember this",
            "make a note",
            "write that down",
            "save a note for me",
            "please remember",
        ),
        _mw_missing,
    ),
)


# -- memory recall ---------------------------------------------------------------------------------
def _seeded(f: Facts, rng: random.Random) -> tuple[History, list[tuple[str, tuple[str, ...], int]]]:
    objs = rng.sample(list(f.real), 3)
    notes = [(*_note(rng), o.id) for o in objs]
    hist = History(
        memory=[
            MemorySeed(kind="object", text=f"{o.label} {n}", object_id=o.id)
            for o, (n, _, _) in zip(objs, notes, strict=True)
        ]
    )
    return hist, notes


def _mr_object(f: Facts, rng: random.Random) -> Filled | None:
    hist, notes = _seeded(f, rng)
    target = f.model.object(notes[0][2])
    assert target is not None
    return Filled(
        {"obj": ref_phrases(target)},
        [call("recall", object_id=oid(f, target))],
        ExpectedEffect(result_ids=[f.ids(target)]),
        history=hist,
        tags=("history",),
    )


def _mr_query(f: Facts, rng: random.Random) -> Filled | None:
    hist, notes = _seeded(f, rng)
    note, kws, _ = notes[0]
    return Filled(
        {"topic": note.replace("is ", "").replace("has ", "")},
        [call("recall", query=text(*kws))],
        history=hist,
        tags=("history",),
    )


def _mr_place(f: Facts, rng: random.Random) -> Filled | None:
    place = rng.choice(f.scene.layout.places).name
    return Filled({"place": place}, [call("recall", place=s(place)), call("recall", query=text(place))])


def _mr_ray(f: Facts, rng: random.Random) -> Filled | None:
    hist, notes = _seeded(f, rng)
    target = f.model.object(notes[0][2])
    assert target is not None
    return Filled(
        {},
        [call("recall", object_id=oid(f, target))],
        ExpectedEffect(result_ids=[f.ids(target)]),
        history=hist,
        ray_target=target,
        tags=("deixis", "history"),
    )


def _mr_oos(f: Facts, rng: random.Random) -> Filled | None:
    return Filled(
        {"what": rng.choice(("had for breakfast", "watched last night", "said at my birthday"))},
        [no_call()],
        tags=("irrelevance",),
    )


MEMORY_RECALL = (
    Intent(
        "memory_recall",
        "by_object",
        (
            "what did I note about {obj}?",
            "any notes on {obj}",
            "what do you remember about {obj}",
            "recall the annotations for {obj}",
            "did we write anything about {obj}?",
        ),
        _mr_object,
    ),
    Intent(
        "memory_recall",
        "by_text",
        (
            "what did we say was {topic}?",
            "which notes mention {topic}",
            "recall anything about {topic}",
            "do you remember what {topic}",
            "search my notes for {topic}",
        ),
        _mr_query,
    ),
    Intent(
        "memory_recall",
        "by_place",
        (
            "what do you remember about the {place}?",
            "any notes on the {place}",
            "recall what we marked at the {place}",
            "what's stored about the {place}",
            "tell me my notes for the {place}",
        ),
        _mr_place,
    ),
    Intent(
        "memory_recall",
        "ray",
        (
            "any notes on this?",
            "what did I say about that one",
            "do you remember anything about this",
            "recall my notes for the thing I'm pointing at",
            "did I annotate this?",
        ),
        _mr_ray,
    ),
    Intent(
        "memory_recall",
        "oos_personal",
        (
            "do you remember what I {what}?",
            "what have I {what}",
            "remind me what I {what}",
            "can you recall what I {what}",
            "tell me what I {what}",
        ),
        _mr_oos,
    ),
)


# -- viewpoint -------------------------------------------------------------------------------------
def _vp_id(f: Facts, rng: random.Random) -> Filled | None:
    obj, slots, tags = id_ref(f, rng, f.real)
    return Filled(
        slots,
        [call("set_viewpoint", object_id=oid(f, obj))],
        ExpectedEffect(viewpoint_object=f.ids(obj)),
        tags=tags,
    )


def _vp_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    return Filled(
        {},
        [call("set_viewpoint", object_id=oid(f, obj))],
        ExpectedEffect(viewpoint_object=f.ids(obj)),
        ray_target=obj,
        tags=("deixis",),
    )


def _vp_point(f: Facts, rng: random.Random) -> Filled | None:
    p = f.free_floor_point(rng)
    x, y = round(p[0], 1), round(p[1], 1)
    return Filled(
        {"x": f"{x:g}", "y": f"{y:g}"},
        [call("set_viewpoint", point=point((x, y, 0.0), 0.15))],
        ExpectedEffect(viewpoint_point=(x, y, 0.0)),
        tags=("units",),
    )


def _vp_unique(f: Facts, rng: random.Random) -> Filled | None:
    obj = pick(rng, f.unique())
    if obj is None:
        return None
    return Filled(
        {"label": obj.label},
        [call("set_viewpoint", object_id=oid(f, obj))],
        ExpectedEffect(viewpoint_object=f.ids(obj)),
    )


def _vp_missing(f: Facts, rng: random.Random) -> Filled | None:
    return Filled({}, [clarify()], tags=("clarify",), note="no grounding")


VIEWPOINT = (
    Intent(
        "viewpoint",
        "by_id",
        (
            "show me {obj}",
            "move my view to {obj}",
            "take me to {obj}",
            "focus the view on {obj}",
            "let me look at {obj}",
        ),
        _vp_id,
    ),
    Intent(
        "viewpoint",
        "ray",
        (
            "zoom in on that",
            "focus on this",
            "take me over there to that object",
            "move the view to the thing I'm pointing at",
            "let me see this one up close",
        ),
        _vp_ray,
    ),
    Intent(
        "viewpoint",
        "point",
        (
            "move the camera to x {x} y {y}",
            "set the view to {x}, {y}",
            "put my viewpoint at coordinates {x} {y}",
            "jump the view to x={x}, y={y}",
            "look from the point {x} {y}",
        ),
        _vp_point,
    ),
    Intent(
        "viewpoint",
        "unique_label",
        (
            "show me the {label}",
            "take me to the {label}",
            "let me see the {label}",
            "focus on the {label}",
            "move my view to the {label}",
        ),
        _vp_unique,
    ),
    Intent(
        "viewpoint",
        "missing",
        (
            "look over there",
            "show me that",
            "take me there",
            "move the view over there",
            "focus on it",
        ),
        _vp_missing,
    ),
)


# -- navigation ------------------------------------------------------------------------------------
def _pend_obj(f: Facts, obj_ids: list[int]) -> ExpectedEffect:
    return ExpectedEffect(pending=[ProposalSpec(action="navigate_to", targets=[obj_ids])])


def _nav_id(f: Facts, rng: random.Random) -> Filled | None:
    obj, slots, tags = id_ref(f, rng, f.reachable)
    return Filled(
        slots,
        [call("navigate_to", ("standoff_m",), object_id=oid(f, obj))],
        _pend_obj(f, f.ids(obj)),
        tags=tags,
    )


def _nav_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    return Filled(
        {},
        [call("navigate_to", ("standoff_m",), object_id=oid(f, obj))],
        _pend_obj(f, f.ids(obj)),
        ray_target=obj,
        tags=("deixis",),
    )


def _nav_floor(f: Facts, rng: random.Random) -> Filled | None:
    p = f.free_floor_point(rng)
    return Filled(
        {},
        [call("navigate_to", ("standoff_m",), point=point(p))],
        ExpectedEffect(pending=[ProposalSpec(action="navigate_to", point=p)]),
        floor_point=p,
        tags=("floor_point",),
    )


def _nav_place(f: Facts, rng: random.Random) -> Filled | None:
    place = rng.choice(f.scene.layout.places)
    return Filled(
        {"place": place.name},
        [call("navigate_to", ("standoff_m",), place=s(place.name))],
        ExpectedEffect(pending=[ProposalSpec(action="navigate_to", point=place.point, tolerance=0.5)]),
    )


_STANDOFF = (
    (2.0, ("2 metres", "two meters", "2 m")),
    (0.5, ("half a metre", "50 centimetres", "0.5 m")),
    (1.0, ("one metre", "1 m", "100 cm")),
    (1.5, ("1.5 metres", "one and a half meters", "150 cm")),
)


def _nav_standoff(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    d, words = rng.choice(_STANDOFF)
    return Filled(
        {"obj": ref_phrases(obj), "d": words},
        [call("navigate_to", object_id=oid(f, obj), standoff_m=num(d, 0.01))],
        _pend_obj(f, f.ids(obj)),
        tags=("units",),
    )


NAVIGATION = (
    Intent(
        "navigation",
        "object_id",
        (
            "send the robot to {obj}",
            "go to {obj}",
            "drive over to {obj}",
            "robot, move to {obj}",
            "walk the robot to {obj}",
        ),
        _nav_id,
    ),
    Intent(
        "navigation",
        "ray_object",
        (
            "go to that",
            "send the robot over to this object",
            "drive to the thing I'm pointing at",
            "robot, go there, to that one",
            "move next to this",
        ),
        _nav_ray,
    ),
    Intent(
        "navigation",
        "floor_point",
        (
            "go there",
            "walk over here",
            "send the robot to this spot",
            "drive to the point I marked",
            "move to where I'm pointing on the floor",
        ),
        _nav_floor,
    ),
    Intent(
        "navigation",
        "named_place",
        (
            "go to the {place}",
            "send the robot to the {place}",
            "drive back to the {place}",
            "head over to the {place}",
            "robot, return to the {place}",
        ),
        _nav_place,
    ),
    Intent(
        "navigation",
        "standoff",
        (
            "go to {obj} and stop {d} away",
            "approach {obj} but keep {d} distance",
            "drive to {obj}, staying {d} from it",
            "move to {obj} with a standoff of {d}",
            "send the robot {d} from {obj}",
        ),
        _nav_standoff,
    ),
)


# -- missions --------------------------------------------------------------------------------------
def _pend_mission(name: str, targets: list[list[int]]) -> ExpectedEffect:
    return ExpectedEffect(pending=[ProposalSpec(action="start_mission", mission=name, targets=targets)])


def _m_inspect(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    return Filled(
        {"obj": ref_phrases(obj)}, [mission("inspect", [f.ids(obj)])], _pend_mission("inspect", [f.ids(obj)])
    )


def _m_reinspect(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice([o for o in f.worst_quality() if o in f.reachable][:8])
    return Filled(
        {"obj": ref_phrases(obj)},
        [mission("reinspect", [f.ids(obj)])],
        _pend_mission("reinspect", [f.ids(obj)]),
    )


def _m_approach_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    return Filled(
        {},
        [mission("approach", [f.ids(obj)]), call("navigate_to", ("standoff_m",), object_id=oid(f, obj))],
        ExpectedEffect(pending=[ProposalSpec(action="any", targets=[f.ids(obj)])]),
        ray_target=obj,
        tags=("deixis",),
    )


def _m_patrol(f: Facts, rng: random.Random) -> Filled | None:
    objs = rng.sample(list(f.reachable), 3)
    return Filled(
        {"a": ref_phrases(objs[0]), "b": ref_phrases(objs[1]), "c": ref_phrases(objs[2])},
        [mission("patrol", [f.ids(o) for o in objs], ordered=True)],
        _pend_mission("patrol", [f.ids(o) for o in objs]),
    )


def _m_cancel(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    hist = History(running_mission=MissionSeed(mission="inspect", target_ids=[obj.id]))
    return Filled(
        {},
        [call("cancel_mission", ("mission_id",))],
        ExpectedEffect(missions_cancelled=True),
        history=hist,
        tags=("history",),
    )


MISSION = (
    Intent(
        "mission",
        "inspect",
        (
            "inspect {obj}",
            "run an inspection of {obj}",
            "go and inspect {obj}",
            "I want the robot to inspect {obj}",
            "start an inspect mission on {obj}",
        ),
        _m_inspect,
    ),
    Intent(
        "mission",
        "reinspect",
        (
            "reinspect {obj}, it looks blurry",
            "scan {obj} again",
            "do a reinspection of {obj}",
            "{obj} is poorly reconstructed, re-scan it",
            "get better views of {obj}",
        ),
        _m_reinspect,
    ),
    Intent(
        "mission",
        "approach_ray",
        (
            "approach this",
            "get close to that one",
            "approach the object I'm pointing at",
            "robot, approach that",
            "move up to this thing",
        ),
        _m_approach_ray,
    ),
    Intent(
        "mission",
        "patrol",
        (
            "patrol {a}, {b} and {c}",
            "start a patrol over {a}, {b}, {c}",
            "do rounds between {a}, {b} and {c}",
            "patrol past {a} then {b} then {c}",
            "set up a patrol: {a}, {b}, {c}",
        ),
        _m_patrol,
    ),
    Intent(
        "mission",
        "cancel",
        (
            "stop the robot",
            "abort the mission",
            "cancel what the robot is doing",
            "halt, cancel the mission",
            "stop everything now",
        ),
        _m_cancel,
    ),
)


# -- multi-turn ------------------------------------------------------------------------------------
def _nav_history(f: Facts, rng: random.Random) -> tuple[History, list[int]]:
    obj = rng.choice(f.reachable)
    dec = tool_decision("navigate_to", object_id=obj.id)
    turn = HistoryTurn(
        utterance=f"go to the {obj.label} {obj.id}",
        scene_version=f.version,
        decision=dec,
        reply=f"Go to {obj.label} {obj.id}. Confirm?",
    )
    return History(turns=[turn], pending=dec), f.ids(obj)


def _mt_confirm(f: Facts, rng: random.Random) -> Filled | None:
    hist, ids = _nav_history(f, rng)
    return Filled(
        {},
        [confirm(True)],
        ExpectedEffect(robot_goal=ProposalSpec(action="navigate_to", targets=[ids])),
        history=hist,
        tags=("history",),
    )


def _mt_decline(f: Facts, rng: random.Random) -> Filled | None:
    hist, _ = _nav_history(f, rng)
    return Filled({}, [confirm(False)], ExpectedEffect(), history=hist, tags=("history",))


def _mt_anaphora(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    dec = tool_decision("highlight_objects", mode="set", object_ids=[obj.id])
    hist = History(
        turns=[
            HistoryTurn(
                utterance=f"highlight {obj.label} {obj.id}",
                scene_version=f.version,
                decision=dec,
                reply=f"Highlighted {obj.label} {obj.id}.",
            )
        ],
        highlights=[obj.id],
    )
    return Filled({}, [call("describe_object", object_id=oid(f, obj))], history=hist, tags=("history",))


def _mt_there(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.reachable)
    dec = tool_decision("describe_object", object_id=obj.id)
    hist = History(
        turns=[
            HistoryTurn(
                utterance="what is this?",
                scene_version=f.version,
                decision=dec,
                reply=f"That is {obj.label} {obj.id}.",
            )
        ]
    )
    return Filled(
        {},
        [call("navigate_to", ("standoff_m",), object_id=oid(f, obj))],
        _pend_obj(f, f.ids(obj)),
        history=hist,
        tags=("history",),
    )


def _mt_ellipsis(f: Facts, rng: random.Random) -> Filled | None:
    labels = sorted(f.by_label)
    if len(labels) < 2:
        return None
    a, b = rng.sample(labels, 2)
    dec = tool_decision("list_objects", label=a)
    hist = History(
        turns=[
            HistoryTurn(
                utterance=f"how many {a}s are there",
                scene_version=f.version,
                decision=dec,
                reply=f"There are {f.count(a)}.",
            )
        ]
    )
    return Filled(
        {"label": b},
        [call("list_objects", ("limit", "offset", "sort_by"), label=s(b))],
        history=hist,
        tags=("history",),
    )


MULTI_TURN = (
    Intent(
        "multi_turn",
        "confirm",
        ("yes", "yes, go ahead", "confirm", "do it", "okay, send it", "sure, go"),
        _mt_confirm,
    ),
    Intent(
        "multi_turn",
        "decline",
        ("no", "no, cancel that", "don't go", "never mind", "no, stay where you are"),
        _mt_decline,
    ),
    Intent(
        "multi_turn",
        "anaphora_describe",
        (
            "now describe it",
            "tell me more about it",
            "what is it exactly?",
            "give me its details",
            "and what do you know about that one",
        ),
        _mt_anaphora,
    ),
    Intent(
        "multi_turn",
        "anaphora_navigate",
        (
            "send the robot there",
            "ok, go to it",
            "drive the robot over to it",
            "now move next to it",
            "go over to that object",
        ),
        _mt_there,
    ),
    Intent(
        "multi_turn",
        "ellipsis",
        (
            "and the {label}?",
            "what about the {label}",
            "same for the {label}",
            "and how many of the {label}",
            "now the {label}",
        ),
        _mt_ellipsis,
    ),
)

_ = (ArgSpec, pick)
