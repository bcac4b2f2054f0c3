"""Intent frames that need the grounding first: collision intent (refused), the operator's camera versus
the robot, size questions, measurements and "between" questions, and what is near a named place.

Each is a general verb frame tried before the older, broader frames (see ``_rules._INTENTS``).
"""

from __future__ import annotations

import re
from typing import Any

from ._decisions import Decision, RefuseDecision, ToolCallDecision
from ._rules_base import RuleContext, _clarify_target, _clean_np, _place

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
