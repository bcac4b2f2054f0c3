"""Intents of the acting families: memory write / recall, viewpoint, navigation, missions, multi-turn."""

from __future__ import annotations

import random

from ._cases import ExpectedEffect, History, MemorySeed
from ._expect import call, clarify, no_call, oid, point, s, text
from ._facts import Facts
from ._intent_base import Filled, Intent, id_ref, pick, ref_phrases

_NOTES = (
    ("is broken", ("broken",)),
    ("needs cleaning", ("cleaning", "clean")),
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
    note, kws, target_id = notes[0]
    target = f.model.object(target_id)
    assert target is not None
    return Filled(
        {"topic": note.replace("is ", "").replace("has ", "")},
        [call("recall", query=text(*kws))],
        ExpectedEffect(result_ids=[f.ids(target)]),
        history=hist,
        tags=("history",),
    )


def _mr_place(f: Facts, rng: random.Random) -> Filled | None:
    place = rng.choice(f.scene.layout.places).name
    return Filled(
        {"place": place},
        [call("recall", place=s(place)), call("recall", query=text(place))],
        ExpectedEffect(result_places=[place]),  # the answer includes what is remembered as that place
    )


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
