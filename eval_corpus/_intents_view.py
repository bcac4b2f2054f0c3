"""Intents of the spatial, quality and highlight families."""

from __future__ import annotations

import math
import random

from scene_model import SceneObject

from ._cases import ArgSpec, ExpectedEffect, History
from ._expect import call, enum, num, oid, oids, plural, s
from ._facts import Facts
from ._intent_base import Filled, Intent, pick, ref_phrases

# -- spatial ---------------------------------------------------------------------------------------
_SPATIAL_LIMIT = 10  # spatial_query and quality_report answer this many objects by default


def _on(f: Facts, rng: random.Random) -> Filled | None:
    sup = pick(rng, f.supports())
    if sup is None:
        return None
    # the answer must name what rests right on the mapped top (a partly mapped support's box can end
    # below the real top: whether an object 10 cm above it is "on" it is a measurement detail)
    resting = [o for o in f.on_top(sup) if abs(o.aabb.min[2] - sup.aabb.max[2]) <= 0.04]
    if not resting:
        return None
    return Filled(
        {"obj": ref_phrases(sup)},
        [call("spatial_query", ("limit", "label", "viewpoint"), relation=enum("on"), target_id=oid(f, sup))],
        ExpectedEffect(result_ids=[f.ids(o) for o in resting[:_SPATIAL_LIMIT]]),
        tags=("relation",),
    )


def _nearest_to(f: Facts, rng: random.Random) -> Filled | None:
    labels = f.duplicated_labels(2)
    anchors = f.unique() or list(f.real)
    if not labels or not anchors:
        return None
    label = rng.choice(labels)
    anchor = rng.choice([a for a in anchors if a.label != label] or anchors)
    phr = (f"the {anchor.label}",) if f.count(anchor.label) == 1 else ref_phrases(anchor)
    others = [o for o in f.by_label[label] if o.id != anchor.id]
    nearest = f.ranked(others, lambda o: f.box_gap(anchor, o), 1, margin=0.2)
    if nearest is None:
        return None
    return Filled(
        {"label": label, "anchor": phr},
        [
            call(
                "spatial_query",
                ("limit", "viewpoint", "radius_m"),
                relation=enum("nearest"),
                label=s(label),
                target_id=oid(f, anchor),
            )
        ],
        ExpectedEffect(result_top=f.ids(nearest[0])),
        tags=("relation", "superlative"),
    )


def _distance(f: Facts, rng: random.Random) -> Filled | None:
    a, b = rng.sample(list(f.real), 2)
    pa, pb = ref_phrases(a), ref_phrases(b)
    first = call(
        "spatial_query",
        ("limit", "viewpoint"),
        relation=enum("distance"),
        target_id=oid(f, a),
        second_id=oid(f, b),
    )
    swapped = call(
        "spatial_query",
        ("limit", "viewpoint"),
        relation=enum("distance"),
        target_id=oid(f, b),
        second_id=oid(f, a),
    )
    return Filled(
        {"a": pa, "b": pb},
        [first, swapped],
        ExpectedEffect(result_ids=[f.ids(a), f.ids(b)], result_exact=True),
        tags=("relation", "units"),
    )


_RADII = (
    (2.0, ("2 metres", "two meters", "2 m")),
    (0.5, ("half a metre", "50 centimetres", "0.5 m")),
    (1.0, ("one metre", "1 meter", "100 cm")),
    (1.5, ("1.5 metres", "one and a half meters", "150 centimetres")),
    (3.0, ("3 metres", "three meters", "3 m")),
)


def _near_radius(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    r, words = rng.choice(_RADII)
    # clearly within the radius (box to box) the answer must name, when all that may be near it (by
    # any measure: the floor-plan gap is the smaller) fit in one answer
    within = [o for o in f.real if o.id != obj.id and f.box_gap(obj, o) <= 0.8 * r]
    maybe = [o for o in f.active if o.id != obj.id and f.box_gap(obj, o, xy_only=True) <= 1.2 * r]
    if not within or len(maybe) > _SPATIAL_LIMIT:
        return None
    return Filled(
        {"obj": ref_phrases(obj), "r": words},
        [
            call(
                "spatial_query",
                ("limit", "label", "viewpoint"),
                relation=enum("near"),
                target_id=oid(f, obj),
                radius_m=num(r, 0.01),
            )
        ],
        ExpectedEffect(result_ids=[f.ids(o) for o in within]),
        tags=("relation", "units"),
    )


def _on_side(f: Facts, obj: SceneObject, left: bool, who: str) -> list[int]:
    """Ids of the objects on that side of ``obj`` as seen from the viewer (the robot's pose, or the
    operator's: the benchmark's headset reports the operator at the scene's first named place)."""
    if who == "robot":
        if f.model.robot is None:
            return []
        vx, vy = f.model.robot.position[0], f.model.robot.position[1]
    elif f.scene.layout.places:
        vx, vy = f.scene.layout.places[0].point[0], f.scene.layout.places[0].point[1]
    else:
        return []
    fx, fy = obj.centroid[0] - vx, obj.centroid[1] - vy
    n = math.hypot(fx, fy)
    if n < 0.5:
        return []
    lx, ly = -fy / n, fx / n  # the viewer's left at the object
    sign = 1.0 if left else -1.0
    return sorted(
        {
            i
            for o in f.active
            if o.id != obj.id
            and sign * ((o.centroid[0] - obj.centroid[0]) * lx + (o.centroid[1] - obj.centroid[1]) * ly) > 0.0
            for i in f.ids(o)
        }
    )


def _left_of(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    side = rng.choice(("left_of", "right_of"))
    who = rng.choice(("robot", "operator"))
    on_side = _on_side(f, obj, side == "left_of", who)
    if not on_side:
        return None
    return Filled(
        {
            "obj": ref_phrases(obj),
            "side": side.replace("_of", ""),
            "who": ("the robot", "the robot's view") if who == "robot" else ("me", "my view"),
        },
        [
            call(
                "spatial_query",
                ("limit", "label"),
                relation=enum(side),
                target_id=oid(f, obj),
                viewpoint=enum(who),
            )
        ],
        ExpectedEffect(result_top=on_side),  # the answer's first object is on that side
        tags=("relation",),
    )


SPATIAL = (
    Intent(
        "spatial",
        "on",
        (
            "what's on {obj}?",
            "what is sitting on top of {obj}",
            "list the things on {obj}",
            "anything lying on {obj}?",
            "what has been put on {obj}",
        ),
        _on,
    ),
    Intent(
        "spatial",
        "nearest_to",
        (
            "which {label} is closest to {anchor}?",
            "find the {label} nearest {anchor}",
            "what's the nearest {label} to {anchor}",
            "the {label} that is closest to {anchor}, which one is it",
            "show the {label} next to {anchor}",
        ),
        _nearest_to,
    ),
    Intent(
        "spatial",
        "distance",
        (
            "how far is {a} from {b}?",
            "what's the distance between {a} and {b}",
            "distance from {a} to {b}, please",
            "how many metres between {a} and {b}?",
            "how far apart are {a} and {b}",
        ),
        _distance,
    ),
    Intent(
        "spatial",
        "near_radius",
        (
            "what is within {r} of {obj}?",
            "list everything less than {r} from {obj}",
            "which objects are inside {r} of {obj}",
            "anything within {r} around {obj}?",
            "show what's no more than {r} away from {obj}",
        ),
        _near_radius,
    ),
    Intent(
        "spatial",
        "side_of",
        (
            "what is to the {side} of {obj} from {who}?",
            "what's {side} of {obj} as seen from {who}",
            "from {who}, what lies to the {side} of {obj}",
            "list things on the {side} side of {obj}, from {who}",
            "what do we have {side} of {obj} seen from {who}",
        ),
        _left_of,
    ),
)


# -- quality ---------------------------------------------------------------------------------------
def _quality_default(f: Facts, rng: random.Random) -> Filled | None:
    # the report's worst object is a poorly reconstructed one (low PSNR or coverage: both count as poor)
    poor = sorted({i for o in f.active if _poor(o, _POOR_DB, _POOR_COVERAGE) for i in f.ids(o)})
    return Filled(
        {},
        [call("quality_report", ("limit", "max_psnr_db", "max_coverage"))],
        ExpectedEffect(result_top=poor) if poor else ExpectedEffect(result_count=0),
    )


_POOR_DB, _POOR_COVERAGE = 20.0, 0.4  # clearly poor, whatever threshold the answer used by default


def _poor(o: SceneObject, db: float, coverage: float) -> bool:
    return (o.quality.psnr_db is not None and o.quality.psnr_db < db) or o.coverage < coverage


_DB = (
    (18.0, ("18 dB", "18 decibels", "eighteen dB")),
    (20.0, ("20 dB", "twenty decibels", "20 decibel")),
    (15.0, ("15 dB", "fifteen dB", "15 decibels")),
    (25.0, ("25 dB", "twenty-five dB", "25 decibels")),
)


def _quality_psnr(f: Facts, rng: random.Random) -> Filled | None:
    db, words = rng.choice(_DB)
    # quality_report also lists objects under its default coverage threshold (0.5); either kind counts
    # either answer names an object under the stated PSNR (quality_report also lists objects under its
    # default coverage threshold and ranks by severity; list_objects only those under the PSNR)
    low = sorted({i for o in f.active if _poor(o, db - 0.05, 0.0) for i in f.ids(o)})
    if not low:
        return None
    return Filled(
        {"db": words},
        [
            call("quality_report", ("limit", "max_coverage"), max_psnr_db=num(db, 0.01)),
            call("list_objects", ("limit", "offset", "sort_by"), max_quality_db=num(db, 0.01)),
        ],
        ExpectedEffect(result_ids=[low]),
        tags=("units",),
    )


_COV = (
    (0.4, ("40 percent", "40%", "forty per cent")),
    (0.3, ("30 percent", "30%", "thirty percent")),
    (0.5, ("half", "50 percent", "fifty per cent")),
    (0.25, ("a quarter", "25%", "25 percent")),
)


def _quality_coverage(f: Facts, rng: random.Random) -> Filled | None:
    c, words = rng.choice(_COV)
    # quality_report also lists objects under its default PSNR threshold (22 dB); either kind counts
    low = sorted({i for o in f.active if o.coverage < c - 0.005 for i in f.ids(o)})  # one is named
    if not low:
        return None
    return Filled(
        {"cov": words},
        [
            call("quality_report", ("limit", "max_psnr_db"), max_coverage=num(c, 0.005)),
            call("list_objects", ("limit", "offset", "sort_by"), max_coverage=num(c, 0.005)),
        ],
        ExpectedEffect(result_ids=[low]),
        tags=("units",),
    )


def _quality_object(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    return Filled(
        {"obj": ref_phrases(obj)},
        [call("describe_object", object_id=oid(f, obj))],
        ExpectedEffect(result_ids=[f.ids(obj)], result_exact=True),
    )


def _quality_worst_label(f: Facts, rng: random.Random) -> Filled | None:
    labels = f.duplicated_labels(2)
    if not labels:
        return None
    label = rng.choice(labels)
    worst = f.ranked(
        f.by_label[label],
        lambda o: o.quality.psnr_db if o.quality.psnr_db is not None else -math.inf,
        1,
        margin=1.0,
    )
    if worst is None:
        return None
    return Filled(
        {"label": label, "labels": plural(label)},
        [
            call(
                "list_objects",
                ("limit", "offset", "min_quality_db", "max_quality_db"),
                label=s(label),
                sort_by=enum("quality"),
            )
        ],
        ExpectedEffect(result_top=f.ids(worst[0])),
        tags=("superlative",),
    )


QUALITY = (
    Intent(
        "quality",
        "report",
        (
            "which objects are poorly reconstructed?",
            "give me a quality report",
            "what parts of the map look bad",
            "which things need another scan",
            "show me the badly reconstructed objects",
        ),
        _quality_default,
    ),
    Intent(
        "quality",
        "psnr_threshold",
        (
            "which objects are below {db}?",
            "list everything under {db} PSNR",
            "what's reconstructed worse than {db}",
            "show objects with a PSNR less than {db}",
            "anything rendering below {db}?",
        ),
        _quality_psnr,
    ),
    Intent(
        "quality",
        "coverage_threshold",
        (
            "which objects have less than {cov} coverage?",
            "list the objects seen under {cov}",
            "what is covered below {cov}",
            "show me objects with coverage under {cov}",
            "anything observed less than {cov}?",
        ),
        _quality_coverage,
    ),
    Intent(
        "quality",
        "object_quality",
        (
            "how well is {obj} reconstructed?",
            "what's the quality of {obj}",
            "is {obj} scanned properly?",
            "how good does {obj} look in the map",
            "check the reconstruction of {obj}",
        ),
        _quality_object,
    ),
    Intent(
        "quality",
        "worst_of_label",
        (
            "which {label} is the worst reconstructed?",
            "sort the {labels} by quality",
            "rank the {labels} from worst to best quality",
            "which of the {labels} looks worst",
            "order the {labels} by reconstruction quality",
        ),
        _quality_worst_label,
    ),
)


# -- highlight -------------------------------------------------------------------------------------
def _hl_label(f: Facts, rng: random.Random) -> Filled | None:
    labels = [lb for lb in f.duplicated_labels(2) if f.count(lb) <= 12]
    if not labels:
        return None
    label = rng.choice(labels)
    objs = f.by_label[label]
    exp = [call("highlight_objects", mode=enum("set", "add"), object_ids=oids(f, objs))]
    return Filled({"labels": plural(label)}, exp, ExpectedEffect(highlights=[f.ids(o) for o in objs]))


def _hl_ray(f: Facts, rng: random.Random) -> Filled | None:
    obj = rng.choice(f.real)
    return Filled(
        {},
        [call("highlight_objects", mode=enum("set", "add"), object_ids=oids(f, [obj]))],
        ExpectedEffect(highlights=[f.ids(obj)]),
        ray_target=obj,
        tags=("deixis",),
    )


def _hl_add(f: Facts, rng: random.Random) -> Filled | None:
    a, b = rng.sample(list(f.real), 2)
    return Filled(
        {"obj": ref_phrases(b)},
        [call("highlight_objects", mode=enum("add"), object_ids=oids(f, [b]))],
        ExpectedEffect(highlights=[f.ids(a), f.ids(b)]),
        history=History(highlights=[a.id]),
        tags=("history",),
    )


def _hl_clear(f: Facts, rng: random.Random) -> Filled | None:
    objs = rng.sample(list(f.real), 3)
    return Filled(
        {},
        [
            call(
                "highlight_objects",
                mode=enum("clear"),
                object_ids=ArgSpec(type="object_ids", targets=[], required=False),
            )
        ],
        ExpectedEffect(highlights=[]),
        history=History(highlights=[o.id for o in objs]),
    )


_ORD = ("first", "second", "third")


def _hl_ordinal(f: Facts, rng: random.Random) -> Filled | None:
    options = []
    for lb in f.duplicated_labels(2):
        ordered = f.left_to_right(lb)
        if ordered:
            options.append((lb, ordered))
    if not options:
        return None
    label, objs = rng.choice(options)
    k = rng.randrange(min(3, len(objs)))
    obj = objs[k]
    return Filled(
        {"label": label, "ord": _ORD[k]},
        [call("highlight_objects", mode=enum("set", "add"), object_ids=oids(f, [obj]))],
        ExpectedEffect(highlights=[f.ids(obj)]),
        tags=("ordinal",),
        note="ordinal counted left to right in the robot's view, among instances in front of it",
    )


HIGHLIGHT = (
    Intent(
        "highlight",
        "all_of_label",
        (
            "highlight all the {labels}",
            "mark every one of the {labels}",
            "light up the {labels} for me",
            "can you highlight the {labels}",
            "show all {labels} highlighted",
        ),
        _hl_label,
    ),
    Intent(
        "highlight",
        "ray",
        (
            "highlight this",
            "mark that one",
            "light this up",
            "highlight the thing I'm pointing at",
            "put a highlight on that",
        ),
        _hl_ray,
    ),
    Intent(
        "highlight",
        "add",
        (
            "also highlight {obj}",
            "add {obj} to the highlights",
            "mark {obj} as well",
            "highlight {obj} too",
            "and {obj}, highlight it as well",
        ),
        _hl_add,
    ),
    Intent(
        "highlight",
        "clear",
        (
            "clear the highlights",
            "remove all highlights",
            "unmark everything",
            "turn off the highlighting",
            "reset the highlighted objects",
        ),
        _hl_clear,
    ),
    Intent(
        "highlight",
        "ordinal",
        (
            "highlight the {ord} {label} from the left, as the robot sees it",
            "mark the {ord} {label} from the left in the robot's view",
            "from the robot's point of view, highlight the {ord} {label} counting from the left",
            "light up the {ord} {label} from the left from where the robot stands",
            "in the robot's view, the {ord} {label} from the left: highlight it",
        ),
        _hl_ordinal,
    ),
)
