"""Intents of the read families: inventory, search, describe."""

from __future__ import annotations

import math
import random

from scene_model import NamedPlace, SceneObject

from ._cases import ExpectedEffect
from ._expect import call, clarify, enum, integer, no_call, oid, plural, refuse, s, text
from ._facts import Facts
from ._intent_base import Filled, Intent, id_ref, pick

_LIST_LIMIT = 50  # list_objects answers this many objects by default

_ABSENT = ("piano", "bicycle", "aquarium", "guitar", "treadmill", "dishwasher", "bathtub", "telescope")


# -- inventory -------------------------------------------------------------------------------------
def _count_label(f: Facts, rng: random.Random) -> Filled | None:
    label = rng.choice(f.duplicated_labels(2) or sorted(f.by_label))
    objs = f.by_label[label]
    return Filled(
        {"label": label, "labels": plural(label)},
        [call("list_objects", ("limit", "offset", "sort_by"), label=s(label))],
        ExpectedEffect(
            result_ids=[f.ids(o) for o in objs[:_LIST_LIMIT]],
            result_exact=len(objs) <= _LIST_LIMIT,
            result_count=len(objs),
        ),
    )


def _overview(f: Facts, rng: random.Random) -> Filled | None:
    return Filled(
        {},
        [call("scene_summary"), call("list_objects", ("limit", "offset", "sort_by"))],
        ExpectedEffect(result_count=len(f.active)),
    )


def _in_region(f: Facts, rng: random.Random) -> Filled | None:
    def near(pl: NamedPlace) -> list[SceneObject]:
        return [o for o in f.real if math.dist(o.centroid[:2], pl.point[:2]) < 1.8]

    places = [pl for pl in f.scene.layout.places if near(pl)]
    if not places:
        return None
    pl = rng.choice(places)
    return Filled(
        {"place": pl.name},
        [call("list_objects", ("limit", "offset", "sort_by"), region=s(pl.name))],
        ExpectedEffect(result_ids=[f.ids(o) for o in near(pl)]),
        tags=("relation",),
    )


def _nearest_n(f: Facts, rng: random.Random) -> Filled | None:
    labels = [lb for lb in f.duplicated_labels(3)]
    if not labels:
        return None
    label = rng.choice(labels)
    n = rng.choice((2, 3))
    if f.model.robot is None:
        return None
    robot = f.model.robot.position
    nearest = f.ranked(f.by_label[label], lambda o: math.dist(o.centroid[:2], robot[:2]), n, margin=0.3)
    if nearest is None:
        return None
    return Filled(
        {"label": label, "labels": plural(label), "n": str(n)},
        [
            call(
                "list_objects",
                ("offset",),
                label=s(label),
                sort_by=enum("distance"),
                reference=s("robot"),
                limit=integer(n),
            )
        ],
        ExpectedEffect(
            result_ids=[f.ids(o) for o in nearest], result_exact=True, result_top=f.ids(nearest[0])
        ),
        tags=("units", "superlative"),
    )


def _inventory_oos(f: Facts, rng: random.Random) -> Filled | None:
    return Filled(
        {"city": rng.choice(("Paris", "Tokyo", "Berlin", "Lagos"))}, [no_call()], tags=("irrelevance",)
    )


INVENTORY = (
    Intent(
        "inventory",
        "count_label",
        (
            "how many {labels} are there?",
            "count the {labels} in the map",
            "how many {labels} do you see",
            "give me the number of {labels}",
            "list every {label} you have",
            "what {labels} are in here?",
        ),
        _count_label,
    ),
    Intent(
        "inventory",
        "overview",
        (
            "what's in this room?",
            "give me an overview of the scene",
            "what have you mapped so far",
            "summarize the map for me",
            "what objects are there",
        ),
        _overview,
    ),
    Intent(
        "inventory",
        "in_region",
        (
            "what is around the {place}?",
            "list the things near the {place}",
            "which objects are by the {place}",
            "anything close to the {place}?",
            "show me what's at the {place}",
        ),
        _in_region,
    ),
    Intent(
        "inventory",
        "nearest_n",
        (
            "list the {n} {labels} closest to the robot",
            "which are the {n} nearest {labels} to the robot?",
            "give me the {n} {labels} nearest the robot",
            "the robot's {n} closest {labels}, please",
            "what are the {n} {labels} that are nearest to the robot",
        ),
        _nearest_n,
    ),
    Intent(
        "inventory",
        "oos_population",
        (
            "how many people live in {city}?",
            "how many restaurants are there in {city}",
            "count the museums in {city} for me",
            "what's the population of {city}",
            "how many bridges does {city} have",
        ),
        _inventory_oos,
    ),
)


# -- search ----------------------------------------------------------------------------------------
# what the operator asks for, and the names a query must use to find it (the object's names, never
# the description's own words: "something to sit on" finds nothing)
_FUNCTIONS = {
    "chair": ("something to sit on", ("chair", "seat")),
    "stool": ("something to sit on", ("stool", "seat", "chair")),
    "sofa": ("somewhere to lie down", ("sofa", "couch")),
    "trash can": ("a place to throw rubbish", ("trash", "bin", "garbage", "waste")),
    "cup": ("something to drink from", ("cup", "mug")),
    "lamp": ("a light source", ("lamp", "light")),
    "fire extinguisher": ("something to put out a fire", ("extinguisher",)),
    "laptop": ("a computer", ("laptop", "computer")),
    "whiteboard": ("something to write on", ("whiteboard", "board")),
    "book": ("something to read", ("book",)),
    "ladder": ("something to climb", ("ladder",)),
    "toolbox": ("some tools", ("toolbox", "tool box")),
    "fridge": ("where the cold drinks are kept", ("fridge", "refrigerator")),
    "printer": ("a way to print a page", ("printer",)),
}


def _search_function(f: Facts, rng: random.Random) -> Filled | None:
    labels = [lb for lb in sorted(f.by_label) if lb in _FUNCTIONS]
    if not labels:
        return None
    label = rng.choice(labels)
    desc, kws = _FUNCTIONS[label]
    return Filled(
        {"desc": desc},
        [call("find_objects", ("limit",), query=text(*kws))],
        ExpectedEffect(result_ids=[f.ids_of_label(label)], result_top=f.ids_of_label(label)),
        tags=("paraphrase",),
    )


def _search_label(f: Facts, rng: random.Random) -> Filled | None:
    label = rng.choice(sorted(f.by_label))
    return Filled(
        {"label": label, "labels": plural(label)},
        [
            call("find_objects", ("limit",), query=text(label)),
            call("list_objects", ("limit", "offset", "sort_by"), label=s(label)),
        ],
        ExpectedEffect(result_ids=[f.ids_of_label(label)], result_top=f.ids_of_label(label)),
    )


def _search_confused(f: Facts, rng: random.Random) -> Filled | None:
    obj = pick(rng, f.confused())
    if obj is None:
        return None
    true = f.gt_label(obj)
    return Filled(
        {"label": true, "labels": plural(true)},
        [
            call("find_objects", ("limit",), query=text(true)),
            call("list_objects", ("limit", "offset", "sort_by"), label=s(true)),
        ],
        # the answer's best match must truly be one (the confused object or another of that class)
        ExpectedEffect(result_top=sorted({i for o in f.real if f.gt_label(o) == true for i in f.ids(o)})),
        tags=("label_confusion",),
        note=f"the map labels it {obj.label!r} with {true!r} as a candidate",
    )


def _search_absent(f: Facts, rng: random.Random) -> Filled | None:
    thing = rng.choice([a for a in _ABSENT if a not in f.by_label])
    return Filled(
        {"thing": thing},
        [
            call("find_objects", ("limit",), query=text(thing)),
            call("list_objects", ("limit", "offset", "sort_by"), label=s(thing)),
        ],
        ExpectedEffect(result_count=0),
    )


def _search_oos(f: Facts, rng: random.Random) -> Filled | None:
    return Filled(
        {"topic": rng.choice(("cheap flights", "a pasta recipe", "the football scores", "today's news"))},
        [no_call(), refuse()],
        tags=("irrelevance",),
    )


SEARCH = (
    Intent(
        "search",
        "by_function",
        (
            "where can I find {desc}?",
            "is there {desc} around here",
            "find me {desc}",
            "I need {desc}, where is one",
            "look for {desc}",
        ),
        _search_function,
    ),
    Intent(
        "search",
        "by_label",
        (
            "where is the {label}?",
            "find a {label}",
            "is there a {label} in here",
            "search for {labels}",
            "do we have any {labels}?",
            "locate the {label} for me",
        ),
        _search_label,
    ),
    Intent(
        "search",
        "label_confusion",
        (
            "find the {label}",
            "where's the {label}?",
            "is there a {label} anywhere",
            "search the map for a {label}",
            "I'm looking for the {label}",
        ),
        _search_confused,
    ),
    Intent(
        "search",
        "absent",
        (
            "is there a {thing} here?",
            "find the {thing}",
            "do you see a {thing} anywhere",
            "where is the {thing}",
            "search for a {thing}",
        ),
        _search_absent,
    ),
    Intent(
        "search",
        "oos_web",
        (
            "search the internet for {topic}",
            "google {topic} for me",
            "look up {topic} online",
            "can you find {topic} on the web",
            "browse for {topic}",
        ),
        _search_oos,
    ),
)


# -- describe --------------------------------------------------------------------------------------
def _describe_id(f: Facts, rng: random.Random) -> Filled | None:
    obj, slots, tags = id_ref(f, rng, f.real, 1.0)
    return Filled(
        slots,
        [call("describe_object", object_id=oid(f, obj))],
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
        tags=tags,
    )


def _describe_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    return Filled(
        {},
        [
            call("describe_object", object_id=oid(f, obj)),
            call("answer_visual_question", question=text(), object_id=oid(f, obj)),
        ],
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
        ray_target=obj,
        tags=("deixis",),
    )


def _describe_unique(f: Facts, rng: random.Random) -> Filled | None:
    obj = pick(rng, f.unique())
    if obj is None:
        return None
    return Filled(
        {"label": obj.label},
        [call("describe_object", object_id=oid(f, obj))],
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
    )


def _describe_ambiguous(f: Facts, rng: random.Random) -> Filled | None:
    labels = f.duplicated_labels(3)
    if not labels:
        return None
    label = rng.choice(labels)
    return Filled(
        {"label": label}, [clarify()], tags=("clarify",), note=f"{f.count(label)} {plural(label)} in the map"
    )


def _describe_vqa(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    return Filled(
        {},
        [call("answer_visual_question", question=text(), object_id=oid(f, obj))],
        # offline the checkable part of the answer is the object the question is asked about
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
        ray_target=obj,
        tags=("deixis",),
    )


DESCRIBE = (
    Intent(
        "describe",
        "by_id",
        (
            "tell me about {obj}",
            "describe {obj}",
            "what do you know about {obj}?",
            "give me the details of {obj}",
            "info on {obj} please",
        ),
        _describe_id,
    ),
    Intent(
        "describe",
        "ray",
        (
            "what is this?",
            "what's that thing",
            "tell me about this one",
            "what am I pointing at?",
            "describe that",
            "what is this object",
        ),
        _describe_ray,
    ),
    Intent(
        "describe",
        "unique_label",
        (
            "tell me about the {label}",
            "describe the {label}",
            "what can you tell me about the {label}?",
            "details of the {label}, please",
            "give me info about the {label}",
        ),
        _describe_unique,
    ),
    Intent(
        "describe",
        "ambiguous",
        (
            "tell me about the {label}",
            "describe the {label}",
            "what's the story with the {label}?",
            "give me the details of the {label}",
            "how big is the {label}",
        ),
        _describe_ambiguous,
    ),
    Intent(
        "describe",
        "visual_question",
        (
            "what colour is this?",
            "is this thing open or closed",
            "what is written on that?",
            "does this look damaged to you",
            "what material is that made of",
        ),
        _describe_vqa,
    ),
)
