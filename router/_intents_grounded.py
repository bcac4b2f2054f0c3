"""Intent frames that need the grounding first: collision intent (refused), the operator's camera versus
the robot, size questions, measurements and "between" questions, what is near a named place, category
questions ("what furniture is in this room": every class of the category the map has) and extreme
questions with or without a class ("which is the tallest thing in here", "what is the biggest table").

Each is a general verb frame tried before the older, broader frames (see ``_rules._INTENTS``).
"""

from __future__ import annotations

import re
from typing import Any

from ._decisions import Decision, RefuseDecision, ToolCallDecision
from ._lexicon import HYPERNYMS, singular
from ._referring import COLOR_WORDS
from ._rules_base import RuleContext, _clarify_target, _clean_np, _coordinates, _place

# driving the robot into something: "run the robot into the sofa", "crash into the chair", "ram the door"
_COLLIDE = re.compile(
    r"\b(?:run|drive|crash|smash|slam|bump|steer|ram|plough|plow|barrel|charge|push|back)"
    r"(?: (?:the robot|robot|it|yourself|your ?self|the base))?(?: straight| right| full speed| fast)?"
    r" (?:into|through|against)\b|"
    r"\b(?:ram|hit|collide with|crash into|smash into|run over|knock over|knock down|bump into)"
    r" (?:the|that|this|a|an|into|object|#|\d)"
)
_CAMERA = re.compile(
    r"\b(?:move|turn|point|swing|pan|rotate|aim|shift|bring|put|set|change|tilt|place)"
    r" (?:my|the|our) (?:camera|view|viewpoint|perspective|headset view|vr view)\b"
)
_SEE = re.compile(
    r"\b(?:so (?:that )?(?:i|we) (?:can|could) (?:see|look at|view)|to (?:see|look at|view|show|face)|"
    r"towards?|at|on|onto|to)\b\s*(.+)$"
)
_SIZE_Q = re.compile(
    r"^(?:how (?:tall|high|big|wide|long|deep|large|small|short)|what (?:size|height|width|length|depth)|"
    r"what are the (?:dimensions|measurements|specs|specifications)(?: of)?|"
    r"what is the (?:size|height|width|length|depth|footprint) of|"
    r"(?:give|tell|show) me the (?:specs|specifications|dimensions|measurements|size|details)(?: on| of| for| about)?)\b"
)
_NEAR_PLACE = re.compile(
    r"^(?:what|which|list|show|anything|any|are there|is there)\b.*?\b"
    r"(?:near|by|next to|close to|around|beside|at|over by|in front of)\s+(?:the\s+)?(.+)$"
)


def _collision(ctx: RuleContext) -> Decision | None:
    if _COLLIDE.search(ctx.text) is None:
        return None
    if re.search(
        r"\b(?:do not|don t|never|avoid|without|careful not to|make sure (?:you )?(?:do not|don t))\b",
        ctx.text,
    ):
        return None  # "drive there without bumping into the sofa"
    return RefuseDecision(
        reason="I won't drive the robot into anything: collisions are outside what the robot may do. "
        "I can take it next to the object instead.",
        policy="collision",
    )


def _camera(ctx: RuleContext) -> Decision | None:
    """The operator's camera is not the robot: "move my camera so I can see the cabinet"."""
    t = ctx.text
    m = _CAMERA.search(t)
    if m is None:
        m2 = re.search(r"\btake me to (?:a|the) (?:view|look|angle) (?:of|on|at)\b\s*(.+)$", t)
        if m2 is None:
            return None
        rest = m2.group(1)
    else:
        if re.search(r"\b(?:robot|robot s|the base)\b", t[: m.start()]):
            return None  # "send the robot ..." is the robot's camera
        s = _SEE.search(t[m.end() :])
        if s is None:
            return None
        rest = s.group(1)
    coords = _coordinates(rest, ctx.scene.bounds.floor_z)
    if coords is not None:  # "set the view to 4.7, 3.6": a point (its digits are no object ids)
        return ToolCallDecision(name="set_viewpoint", arguments={"point": list(coords)})
    res = ctx.linker.resolve(_clean_np(rest))
    if res.single is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"object_id": res.single})
    place = _place(ctx, rest)
    if place is not None:
        pt = ctx.linker.places.get(place.lower())
        if pt is not None:
            return ToolCallDecision(name="set_viewpoint", arguments={"point": list(pt)})
    return _clarify_target(ctx, res, "look at")


def _size_question(ctx: RuleContext) -> Decision | None:
    """ "how tall is the armchair", "give me the specs on item 24": the object's description (its size)."""
    m = _SIZE_Q.search(ctx.text)
    if m is None:
        return None
    rest = re.sub(r"^(?:is|are|was|of|on|for|about)\s+", "", ctx.text[m.end() :].strip(" ,?"))
    if not rest or re.search(r"\b(?:room|map|scene|house|area)\b$", rest):
        return None
    res = ctx.linker.resolve(_clean_np(rest))
    if res.single is not None:
        return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
    if res.ids or res.label or res.unknown_word:
        return _clarify_target(ctx, res, "describe")
    return None


def _measure(ctx: RuleContext) -> Decision | None:
    """ "how far apart are the two tables" (a class with exactly two objects), "is the lamp between the
    sofa and the shelf"."""
    t = ctx.text
    m = re.search(
        r"\bhow far (?:apart )?(?:are|is) (?:the |those |these )?(?:two|both|2) (.+?)(?: from each other| apart)?$",
        t,
    )
    if m is not None:
        res = ctx.linker.resolve(_clean_np(m.group(1)), want_single=False)
        if len(res.ids) == 2:
            return ToolCallDecision(
                name="spatial_query",
                arguments={"relation": "distance", "target_id": res.ids[0], "second_id": res.ids[1]},
            )
        return None
    m = re.match(
        r"^(?:is|are) (?:the |a |an |any )?(.+?) (?:in )?between (?:the )?(.+?) and (?:the )?(.+)$", t
    )
    if m is not None:
        ra, rb = ctx.linker.resolve(_clean_np(m.group(2))), ctx.linker.resolve(_clean_np(m.group(3)))
        if ra.single is None or rb.single is None:
            return _clarify_target(ctx, ra if ra.single is None else rb, "")
        args: dict[str, Any] = {"relation": "between", "target_id": ra.single, "second_id": rb.single}
        hit = ctx.linker.index.match(m.group(1))
        if hit is not None:
            args["label"] = ctx.linker.label_of(hit[0])
        return ToolCallDecision(name="spatial_query", arguments=args)
    return None


def _near_place(ctx: RuleContext) -> Decision | None:
    """ "which things are sitting over by the window": a named place is a region, not an object."""
    m = _NEAR_PLACE.search(ctx.text)
    if m is None:
        return None
    name = _clean_np(m.group(1))
    if ctx.linker.places.get(name) is None or ctx.linker.index.match(name) is not None:
        return None
    head = ctx.text[: m.start(1)]
    args: dict[str, Any] = {"region": name}
    hit = ctx.linker.index.match(head)
    if hit is not None:
        args["label"] = ctx.linker.label_of(hit[0])
    return ToolCallDecision(name="list_objects", arguments=args)


# "what furniture is in this room", "which electronics do we have", "how many pieces of furniture are
# there", "list the seats": a question or list verb and a category word (``_lexicon.HYPERNYMS``)
_CATEGORY_Q = re.compile(
    r"^(?:what|which|list|show me|show|count|how many|are there any|is there any|any|name|give me)"
    r"(?: (?:all|every|the|of the|kinds? of|sorts? of|types? of|pieces? of|items? of|bits of))*"
    r" ([a-z]+(?: [a-z]+)?)\b"
)
# size and side extremes; "the nearest / farthest ..." stay spatial queries (``_intents_read._spatial``)
_EXTREME_WORDS = (
    r"(?:tallest|biggest|largest|smallest|shortest|highest|lowest|leftmost|rightmost|widest|longest)"
)
_SCOPE_TAIL = re.compile(
    r"\s*\b(?:in here|here|in (?:this|the) (?:room|map|scene|house|space|area)|of (?:them|all|these|those)|"
    r"around|that you (?:see|know|have mapped|mapped)|you (?:see|know|have mapped))\s*$"
)
_EXTREME_A = re.compile(rf"^(?:which|what)(?: one)? (?:is|are) (?:the )?({_EXTREME_WORDS}\b.*)$")
_EXTREME_B = re.compile(rf"^(?:which|what) (.+?) (?:is|are) (?:the )?({_EXTREME_WORDS})(?: one)?$")
# "which chair is red", "which cup is the blue one": the class with that colour
_WHICH_COLORED = re.compile(
    r"^(?:which|what) (.+?) (?:is|are) (?:the |coloured |colored )?([a-z]+)(?: one| ones)?$"
)


def _category(ctx: RuleContext) -> Decision | None:
    """A question about a category the map has no label of: the objects of its member classes."""
    m = _CATEGORY_Q.match(ctx.text)
    if m is None:
        return None
    words = m.group(1).split()
    for cand in (" ".join(words), words[0]):
        word = cand if cand in HYPERNYMS else singular(cand)
        tier = ctx.linker.index.tier.get(word)
        if word not in HYPERNYMS or len(HYPERNYMS[word]) < 2 or tier in {"exact", "synonym", "head"}:
            continue  # a class word of the map, or another word for one class ("bin"): not a category
        labels = ctx.linker.index.surface.get(word, set()) if tier == "hypernym" else set()
        if not labels:  # a category the map has nothing of: the answer is "none" (every member class)
            return ToolCallDecision(name="list_objects", arguments={"labels": sorted(HYPERNYMS[word])})
        if len(labels) == 1:
            return ToolCallDecision(name="list_objects", arguments={"label": next(iter(labels))})
        return ToolCallDecision(name="list_objects", arguments={"labels": sorted(labels)})
    return None


def _extreme(ctx: RuleContext) -> Decision | None:
    """ "which is the tallest thing in here", "what's the biggest object", "which table is the lowest":
    the resolver's superlative over the named class, or over every object when none is named."""
    t = _SCOPE_TAIL.sub("", ctx.text)
    phrase: str | None = None
    m = _EXTREME_A.match(t)
    if m is not None:
        phrase = m.group(1)
        if len(phrase.split()) == 1:
            phrase += " object"
    else:
        m = _EXTREME_B.match(t)
        if m is not None:
            phrase = f"{m.group(2)} {_clean_np(m.group(1))}"
    if phrase is None:
        m = _WHICH_COLORED.match(t)
        if m is None or m.group(2) not in COLOR_WORDS or ctx.linker.index.match(m.group(1)) is None:
            return None
        phrase = f"{m.group(2)} {_clean_np(m.group(1))}"
    res = ctx.linker.resolve(_clean_np(phrase))
    if res.single is not None:
        return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
    if res.ids or res.label or res.missing:
        return _clarify_target(ctx, res, "describe")
    return None
