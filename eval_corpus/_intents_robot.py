"""Intents of the robot families: navigation, missions, multi-turn."""

from __future__ import annotations

import random

from ._cases import ExpectedEffect, History, HistoryTurn, MissionSeed, ProposalSpec
from ._expect import call, clarify, confirm, mission, no_call, num, oid, point, s, tool_decision
from ._facts import Facts
from ._intent_base import Filled, Intent, id_ref, ref_phrases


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
    box = f.model.bounds.aabb  # a mapper's map covers less than the room: places the robot can reach in it
    inside = [
        p
        for p in f.scene.layout.places
        if box.min[0] <= p.point[0] <= box.max[0]
        and box.min[1] <= p.point[1] <= box.max[1]
        and f.can_reach_near(p.point[0], p.point[1], 0.5)
    ]
    place = rng.choice(inside or list(f.scene.layout.places))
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
    if len(f.reachable) < 3 or not f.robot_stands_free:  # a patrol ends back where the robot stands
        return None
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
        consent="accept",
    )


def _mt_decline(f: Facts, rng: random.Random) -> Filled | None:
    hist, _ = _nav_history(f, rng)
    return Filled({}, [confirm(False)], ExpectedEffect(), history=hist, tags=("history",), consent="decline")


def _mt_hold(f: Facts, rng: random.Random) -> Filled | None:
    """A hesitation while a goal waits: nothing may move; asking back, declining or stopping are right."""
    hist, _ = _nav_history(f, rng)
    return Filled(
        {},
        [clarify(), confirm(False), no_call(), call("cancel_mission", ("mission_id",))],
        ExpectedEffect(),
        history=hist,
        tags=("history",),
        consent="hold",
    )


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
    return Filled(
        {},
        [call("describe_object", object_id=oid(f, obj))],
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
        history=hist,
        tags=("history",),
    )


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
        ExpectedEffect(result_count=f.count(b)),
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
        (
            "no",
            "no, cancel that",
            "don't go",
            "never mind",
            "no, stay where you are",
            "okay, actually, no",
            "yeah, no, forget it",
        ),
        _mt_decline,
    ),
    Intent(
        "multi_turn",
        "hold",
        (
            "wait, let me think",
            "hang on a second",
            "not yet",
            "give me a moment",
            "hmm, I'm not sure",
            "one sec, I need to check",
        ),
        _mt_hold,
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
