"""The rules router: a deterministic semantic parser from an utterance to a decision.

Pipeline: normalise -> detect the intent from verb frames (ordered, most specific first) -> fill its
slots (targets via ``Linker``, numbers with units, filters, the viewer) -> a decision, or a
``clarify`` when a target is ambiguous or a slot is missing, or ``no_call`` for small talk.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from scene_model import SceneModel, SceneObject, Vec3

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
)
from ._grounding import GroundedReference
from ._lexicon import KNOWN_CLASSES, lengths, normalize, singular, singular_phrase
from ._linking import Linker, Resolved, _on

_POLITE = re.compile(
    r"^(?:(?:ok(?:ay)?|so|now|hey|hi|robot|agent|assistant|computer|please|kindly|then|and|alright|well)\b[\s,]*)+"
)
_REQUEST = re.compile(
    r"^(?:(?:can|could|would|will) you (?:please )?|i (?:would like|want|need) (?:you )?to |i would like |"
    r"i want |i need |let us |let me |try to |go ahead and |do me a favou?r and |i wonder |"
    r"(?:can|could|would|will) (?:the robot|it) (?:please )?|i would like the robot to |i want the robot to |"
    r"(?:tell|show) me (?=(?:what|where|which|how|if|whether|who)\b))"
)
_TRAIL = re.compile(r"(?:\s*,?\s*(?:please|thanks|thank you|for me|now|right now|quickly|\?))+$")

SMALL_TALK = re.compile(
    r"^(?:hi|hello|hey|good (?:morning|afternoon|evening|night)|thanks?|thank you|cheers|bye|goodbye|see you|"
    r"how are you|who are you|what is your name|tell me a joke|nice|cool|great|awesome|lol|tell me about yourself|"
    r"what are you|are you (?:a robot|human|alive|real)|how old are you)\b|"
    r"\b(?:weather|joke|football|soccer|recipe|song|music|movie|news|stock|president|capital of|"
    r"meaning of life|your favou?rite|birthday|poem|lunch|dinner)\b"
)


@dataclass
class RuleContext:
    """Everything one parse needs."""

    scene: SceneModel
    linker: Linker
    grounded: GroundedReference
    places: Sequence[str] = ()
    has_mission: bool = False
    raw: str = ""
    text: str = ""
    notes: list[str] = field(default_factory=list)


def strip_request(text: str) -> str:
    t = text
    for _ in range(3):
        t2 = _POLITE.sub("", t).strip()
        t2 = _REQUEST.sub("", t2).strip()
        if t2 == t:
            break
        t = t2
    return _TRAIL.sub("", t).strip(" ,?")


def _after(text: str, pattern: str) -> str | None:
    m = re.search(pattern, text)
    return text[m.end() :].strip(" ,?") if m else None


def _clean_np(np_: str) -> str:
    np_ = re.sub(
        r"\b(?:is|are|located|placed|standing|sitting|right now|at the moment|in the (?:map|scene|room))\b",
        " ",
        np_,
    )
    return re.sub(r"\s+", " ", np_).strip(" ,?")


_DET = re.compile(r"^(?:the|a|an|any|some|all|all the|every|my|our)\s+")


def _query_text(np_: str) -> str:
    q = _clean_np(np_)
    q = _DET.sub("", q)
    q = _DET.sub("", q)
    return singular_phrase(q) if q else q


def _clarify_target(ctx: RuleContext, res: Resolved, what: str) -> ClarifyDecision:
    if res.ambiguous and res.ids:
        labels = res.label or "object"
        ids = ", ".join(str(i) for i in res.ids[:8])
        return ClarifyDecision(
            question=f"Which {labels} do you mean{' to ' + what if what else ''}? I see {len(res.ids)}: {ids}.",
            reason=ClarifyReason.AMBIGUOUS_TARGET,
            candidates=res.ids[:20],
        )
    if res.label and not res.ids:
        return ClarifyDecision(
            question=f"I don't see a {res.label} in the map. Which object do you mean?",
            reason=ClarifyReason.UNKNOWN_TARGET,
        )
    if res.unknown_word:
        return ClarifyDecision(
            question=f"I can't find '{res.unknown_word}' in the map. Which object do you mean?",
            reason=ClarifyReason.UNKNOWN_TARGET,
        )
    return ClarifyDecision(
        question=f"Which object{' should I ' + what if what else ''}? Point at it or name it.",
        reason=ClarifyReason.MISSING_ARGUMENT,
    )


def _target(ctx: RuleContext, np_: str | None) -> Resolved:
    if np_ is None or not np_.strip():
        return ctx.linker.deixis()
    return ctx.linker.resolve(_clean_np(np_))


def _place(ctx: RuleContext, np_: str | None) -> str | None:
    """A known named place the phrase names: exactly, or by its distinctive words ("the dock" -> "charging dock")."""
    if not np_:
        return None
    q = _query_text(np_)
    if not q:
        return None
    qw = set(q.split()) - {"area", "place", "spot", "zone", "the", "corner", "side", "of"}
    best: tuple[int, str] | None = None
    for p in ctx.places:
        pl = re.sub(r"^the ", "", p.lower().replace("_", " "))
        if q == pl or q.endswith(" " + pl) or singular_phrase(pl) == q:
            return p
        pw = set(pl.split()) - {"area", "place", "spot", "zone", "the", "corner", "side", "of"}
        if qw and pw and (qw <= pw or pw <= qw) and ctx.linker.index.match(q) is None:
            score = len(qw & pw)
            if best is None or score > best[0]:
                best = (score, p)
    return best[1] if best is not None else None


_POINT_RE = re.compile(
    r"(?:x\s*=?\s*)?(-?\d+(?:\.\d+)?)\s*(?:m\b)?\s*(?:,|and|\s)\s*(?:y\s*=?\s*)?(-?\d+(?:\.\d+)?)"
    r"(?:\s*(?:,|and|\s)\s*(?:z\s*=?\s*)?(-?\d+(?:\.\d+)?))?"
)


def _coordinates(text: str, floor_z: float) -> Vec3 | None:
    bare = re.fullmatch(
        r"(?:the )?(?:point |position |location |coordinates? )?\(?\s*"
        + _POINT_RE.pattern
        + r"\s*\)?(?: m| meters| metres)?",
        text.strip(),
    )
    if bare is not None:
        x, y, z = bare.group(1), bare.group(2), bare.group(3)
        return (float(x), float(y), float(z) if z is not None else floor_z)
    m = re.search(r"\b(?:point|coordinates?|position|location|x)\b\s*(?:=|of)?\s*" + _POINT_RE.pattern, text)
    if m is None:
        m = re.search(r"\(\s*" + _POINT_RE.pattern + r"\s*\)", text)
    if m is None:
        return None
    x, y, z = m.group(1), m.group(2), m.group(3)
    return (float(x), float(y), float(z) if z is not None else floor_z)


def _standoff(text: str) -> float | None:
    for val, s, _e in lengths(text):
        window = text[max(0, s - 40) : s]
        tail = text[_e : _e + 25]
        if re.search(
            r"\b(?:stay|keep|stop|standoff|distance|away|back|clearance|gap)\b", window + " " + tail
        ):
            return round(val, 4)
    return None


# -- intents -------------------------------------------------------------------------------
def _forget(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not re.search(r"\b(?:forget|delete|remove|erase|drop|discard|clear)\b", t):
        return None
    if not re.search(
        r"\b(?:forget|note|notes|memory|memories|annotation|annotations|remember|comment|label i gave|place|marker)\b",
        t,
    ):
        return None
    if re.search(r"\bhighlight", t):
        return None
    m = re.search(r"\b(?:note|memory|annotation|comment|entry)\s*(?:number|#|id)?\s*(\d+)\b", t)
    if m:
        return ToolCallDecision(name="forget", arguments={"memory_id": int(m.group(1))})
    rest = (
        _after(
            t,
            r"\b(?:forget|delete|remove|erase|drop|discard|clear)\b(?: (?:the|my|all|any))?(?: (?:notes?|memor(?:y|ies)|annotations?|comments?))?(?: (?:about|on|for|of|attached to|called|named|i (?:made|wrote|left) (?:about|on|for)))?",
        )
        or ""
    )
    rest = re.sub(r"^(?:what i (?:said|told you|noted) (?:about|on) )", "", rest)
    m2 = re.search(r"\bplace (?:called |named )?(.+)$", rest)
    place = _place(ctx, m2.group(1) if m2 else rest)
    if place is not None:
        return ToolCallDecision(name="forget", arguments={"place": place})
    res = _target(ctx, rest or None)
    if res.single is not None:
        return ToolCallDecision(name="forget", arguments={"object_id": res.single})
    if m2:
        return ToolCallDecision(name="forget", arguments={"place": _query_text(m2.group(1))})
    return _clarify_target(ctx, res, "forget the note about")


_REMEMBER = r"\b(?:remember|memori[sz]e|note|make a note|take a note|jot down|write down|annotate|record|log|keep in mind|bear in mind)\b"
_NAME_PLACE = re.compile(
    r"\b(?:call|name|label|mark|save|remember|tag|store)\b (?:this|that|here|there|the)?\s*"
    r"(?:spot|place|location|point|position|area|corner|area)?\s*(?:as |is )?(?:the )?(?:place |spot )?"
    r"(?:called |named )?(.+)$"
)


def _remember(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    place_m = re.search(
        r"\b(?:call|name|label|mark|save|remember|tag|store)\b (?:this|that|here|there)\s*(?:spot|place|location|point|position|area|corner)?\s*(?:as|is)?\s*(?:the )?(.+)$",
        t,
    )
    if (
        place_m
        and re.search(r"\b(?:spot|place|location|point|position|area|corner|here|there)\b", t)
        and not re.search(r"\b(?:note|that (?:it|the|this))\b", t[: place_m.start(1)])
    ):
        name = _query_text(place_m.group(1))
        g = ctx.grounded
        args: dict[str, Any] = {"text": name, "place": name}
        if g.object_id is not None and g.source == "selection":
            args["object_id"] = g.object_id
        elif g.point is not None:
            args["point"] = list(g.point)
        elif g.object_id is not None:
            args["object_id"] = g.object_id
        else:
            return ClarifyDecision(
                question=f"Where is {name}? Point at the spot and say it again.",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
        return ToolCallDecision(name="remember", arguments=args)
    ann = re.search(r"\b(?:annotate|tag|label)\b (.+?) (?:with|as|saying) (.+)$", t)
    if ann:
        res = _target(ctx, ann.group(1))
        note = ann.group(2).strip(" '\"")
        if res.single is not None:
            return ToolCallDecision(name="remember", arguments={"text": note, "object_id": res.single})
        return _clarify_target(ctx, res, "annotate")
    m = re.search(_REMEMBER, t)
    if m is None:
        return None
    if (
        re.search(r"\bwhat\b.*\b(?:remember|note)", t)
        or re.search(r"\b(?:do|did) you (?:remember|recall)\b", t)
        or re.search(r"\bremember\b.*\?$", ctx.raw.strip())
    ):
        return None
    body = t[m.end() :].strip(" ,:")
    body = (
        re.sub(r"^(?:that|this|down|of|about|the fact that|it|to yourself)\s*[:,]?\s*", "", body)
        if not re.match(r"^(?:this|that|it) (?:is|was|has|needs|looks)", body)
        else body
    )
    body = re.sub(r"^(?:that|down)\s+", "", body)
    if not body:
        return ClarifyDecision(question="What should I remember?", reason=ClarifyReason.MISSING_ARGUMENT)
    args = {"text": body}
    oid: int | None = None
    if re.search(r"\b(?:this|that|it|here)\b", body):
        d = ctx.linker.deixis()
        oid = d.single
        if (
            oid is None
            and d.point is not None
            and re.search(r"\b(?:here|there|this spot|this place)\b", body)
        ):
            args["point"] = list(d.point)
    if oid is None and "point" not in args:
        res = ctx.linker.resolve(body)
        if res.single is not None and res.source in {"id", "label", "deixis"}:
            oid = res.single
        elif res.ambiguous and res.ids:
            return _clarify_target(ctx, res, "attach the note to")
    if oid is not None:
        args["object_id"] = oid
    if "object_id" not in args and "point" not in args:
        return ClarifyDecision(
            question="Which object or spot should I attach that note to? Point at it or name it.",
            reason=ClarifyReason.MISSING_ARGUMENT,
        )
    return ToolCallDecision(name="remember", arguments=args)


def _recall(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not (
        re.search(r"\b(?:recall|remind me)\b", t)
        or re.search(
            r"\bwhat (?:did|have) (?:i|we) (?:say|said|note|noted|write|written|tell you|told you|mark|marked|remember|save|saved)",
            t,
        )
        or re.search(r"\b(?:do|did) you (?:remember|recall|know anything)\b", t)
        or re.search(r"\bwhat do you remember about\b", t)
        or re.search(
            r"\b(?:notes?|annotations?|memor(?:y|ies)|comments?)\b.*\b(?:about|on|for|attached|saved|there)\b",
            t,
        )
        or re.search(r"\b(?:any|my|all|show|list|read)\b.*\b(?:notes|annotations|memories|comments)\b", t)
        or re.search(r"\b(?:what|which) (?:notes|annotations|memories|comments)\b", t)
        or re.search(
            r"\bwhat (?:did|have|had) (?:i|we) (?:say|said|note|noted|write|wrote|written|tell|told|mark|marked|tag|tagged|"
            r"save|saved|record|recorded|log|logged|annotate|annotated|mention|mentioned|jot|jotted|store|stored)\b|"
            r"\bwhat (?:was|were) (?:i|we) saying\b|\bwhat is (?:saved|stored|noted|recorded|written|remembered) (?:about|for|on)\b|"
            r"\bdid (?:i|we) (?:leave|make|write|add|save|record) (?:a |any )?(?:note|comment|annotation|memo)s?\b|"
            r"\b(?:any|my) (?:notes?|memos?|tags|remarks)\b|\bwhat do you (?:have|know) (?:noted|saved|stored|written down)\b",
            t,
        )
    ):
        return None
    rest = _after(t, r"\b(?:about|on|for|regarding|concerning|attached to|of)\b")
    args: dict[str, Any] = {}
    named_place = re.search(r"\b(?:place|location|spot|area) (?:called |named )?(.+)$", t)
    if named_place:
        where = _place(ctx, named_place.group(1)) or _query_text(named_place.group(1))
        return ToolCallDecision(name="recall", arguments={"place": where})
    if rest:
        place = _place(ctx, rest)
        if place is not None:
            return ToolCallDecision(name="recall", arguments={"place": place})
        res = ctx.linker.resolve(_clean_np(rest))
        if res.single is not None:
            return ToolCallDecision(name="recall", arguments={"object_id": res.single})
        if res.ambiguous and res.ids:
            return _clarify_target(ctx, res, "recall the notes of")
        q = _query_text(rest)
        if q and q not in {"it", "this", "that", "them", "here", "there"}:
            args["query"] = q
    elif re.search(r"\b(?:this|that|it|here|these|those)\b", t) or ctx.grounded.source in {
        "ray",
        "selection",
    }:
        d = ctx.linker.deixis()
        if d.single is not None:
            args["object_id"] = d.single
    return ToolCallDecision(name="recall", arguments=args)


def _mission_status(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if re.search(
        r"\b(?:mission|task|job|errand|navigation|trip)\b.*\b(?:status|progress|going|done|finished|over|complete|state)\b|"
        r"\b(?:status|progress|state) of (?:the )?(?:mission|task|robot|navigation)|"
        r"\b(?:is|has|did) (?:the robot|it|he|she) (?:there|arrived|arrive|finished|done|reached|made it|still moving|moving|stuck)|"
        r"\b(?:are we|is it) there yet\b|\bhow (?:is|far along is) the (?:robot|mission)\b|\bwhat is the robot doing\b|"
        r"\bhow is the (?:mission|task|robot) going\b|\bmission status\b|\bwhere (?:is|are) (?:the robot|you)\b|"
        r"\b(?:robot(?:s)?|your) (?:position|location|pose|status|state)\b|\bwhat are you doing\b|"
        r"^(?:what is the |give me the |any )?(?:status|update|progress)(?: update)?$",
        t,
    ):
        m = re.search(r"\bmission (?:id |number |#)?([a-z]*\d[\w-]*)\b", t) or re.search(r"\b(m\d+)\b", t)
        return ToolCallDecision(name="mission_status", arguments={"mission_id": m.group(1)} if m else {})
    return None


def _split_id_runs(parts: list[str]) -> list[str]:
    """ "objects 1 2" -> "object 1", "object 2": a run of bare numbers names several ids."""
    out: list[str] = []
    for p in parts:
        words = re.sub(r"^(?:the )?(?:objects?|items?|ids?|numbers?)\s+", "", p.strip()).split()
        if len(words) > 1 and all(w.lstrip("#").isdigit() for w in words):
            out.extend(f"object {w.lstrip('#')}" for w in words)
        else:
            out.append(p)
    return out


def _object_group(ctx: RuleContext, phrase: str) -> list[int] | None:
    """A set described by a property instead of names: "everything", "the poorly reconstructed objects",
    "the objects on the table", "everything near the door". None when the phrase is not such a set."""
    p = phrase.strip()
    if re.fullmatch(
        r"(?:all |all the |every |each )?(?:everything|objects|things|items|object|all)(?: in the (?:room|map|scene))?",
        p,
    ):
        return [o.id for o in ctx.scene.active_objects]
    if re.search(
        r"\b(?:poorly|badly|low quality|low coverage|blurry|bad|worst|incomplete|under ?scanned|poor)\b", p
    ) and not ctx.linker.index.match(p):
        return _quality_targets(ctx)
    m = re.match(
        r"^(?:all |all the |the )?(?:objects?|things?|items?|everything|stuff|what is|whatever is|anything)\s*(?:that is |that are |which (?:is|are) )?"
        r"(on top of|on|under|underneath|below|near|next to|close to|around|beside|by) (.+)$",
        p,
    )
    if m is None:
        return None
    ref = ctx.linker.resolve(_clean_np(m.group(2)), want_single=False)
    bases = [b for i in ref.ids if (b := ctx.scene.object(i)) is not None]
    if not bases:
        return None
    word = m.group(1)
    rel = (
        "on"
        if word in {"on", "on top of"}
        else "under"
        if word in {"under", "underneath", "below"}
        else "near"
    )
    base_ids = {b.id for b in bases}
    return [
        o.id
        for o in ctx.scene.active_objects
        if o.id not in base_ids and any(_relation_holds(rel, o, b) for b in bases)
    ]


def _highlight(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not re.search(
        r"\b(?:highlight|highlighted|highlights|highlighting|unhighlight|light up|outline|mark|point out|flag)\b",
        t,
    ) and not re.search(r"\b(?:clear|reset|empty|remove)\b.*\bselection\b|\bdeselect\b", t):
        return None
    if re.search(r"\b(?:clear|reset|empty|remove)\b.*\bselection\b|\bdeselect (?:all|everything)\b", t):
        return ToolCallDecision(name="highlight_objects", arguments={"mode": "clear", "object_ids": []})
    add_to = re.search(
        r"\badd (.+?) to (?:the |my )?(?:highlights?|highlighted (?:objects|set)|selection)\b", t
    )
    if add_to:
        t = "also highlight " + add_to.group(1)
    if (
        re.search(r"\b(?:clear|remove|reset|turn off|unhighlight|no more|stop|hide|drop|get rid of)\b", t)
        or "unhighlight" in t
    ):
        if not re.search(r"\b(?:and|then) highlight\b", t):
            return ToolCallDecision(name="highlight_objects", arguments={"mode": "clear", "object_ids": []})
    mode = (
        "add" if re.search(r"\b(?:also|too|as well|add|additionally|in addition|plus|keep)\b", t) else "set"
    )
    rest = (
        _after(t, r"\b(?:highlight|light up|outline|mark|point out|flag)\b(?: (?:also|too|as well))?") or ""
    )
    rest = re.sub(r"^(?:for me|please)\s+", "", rest)
    rest = re.sub(
        r"\b(?:also|too|as well|to the (?:highlights?|selection)|in the view|for me|on the map|in the map)\b",
        " ",
        rest,
    ).strip()
    group = _object_group(ctx, rest)
    if group is not None:
        if not group:
            return ClarifyDecision(
                question="Nothing in the map matches that.", reason=ClarifyReason.UNKNOWN_TARGET
            )
        return ToolCallDecision(name="highlight_objects", arguments={"mode": mode, "object_ids": group})
    ids: list[int] = []
    parts = _split_id_runs([p for p in re.split(r",|\band\b", rest) if p.strip()] or [""])
    for part in parts:
        res = ctx.linker.resolve(part, want_single=False) if part.strip() else ctx.linker.deixis()
        if not res.ids:
            return _clarify_target(ctx, res, "highlight")
        if res.ambiguous and not re.search(r"\b(?:all|every|each)\b|s\b", part):
            return _clarify_target(ctx, res, "highlight")
        ids.extend(i for i in res.ids if i not in ids)
    return ToolCallDecision(name="highlight_objects", arguments={"mode": mode, "object_ids": ids})


def _viewpoint(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = re.search(
        r"(?:^(?:to )?(?:view|see|look at|have a look at|get a (?:better |closer )?look at)\b|\b(?:look at|focus(?: the (?:view|camera))? on|cent(?:er|re)(?: the (?:view|camera))? on|zoom (?:in )?(?:on|to|into)|"
        r"move (?:the )?(?:camera|view|viewpoint) to|(?:set|change|switch) (?:the )?(?:viewpoint|view|camera) to|"
        r"show me (?:the )?view (?:of|from)|teleport (?:me )?to|take me to|bring me to|fly (?:me )?to|frame|point the camera at|"
        r"(?:move|bring|take|put|place|teleport|transport|jump|fly|shift|switch|change|pan|turn|swing|point|aim|send) "
        r"(?:me|us|my (?:view|viewpoint|camera|perspective)|the (?:view|viewpoint|camera|perspective)|our view)(?: over)? (?:to|at|towards?|on|onto|near|next to)|"
        r"let me (?:see|look at|view|have a look at|get a (?:better |closer )?look at)|i (?:want|would like|wanna|need) to (?:see|look at|view)|"
        r"(?:get|give) me a (?:better |closer |good )?(?:view|look|angle) (?:of|at|on)|can i (?:see|look at|get a (?:better |closer )?look at)|"
        r"show me (?:the )?(?:view|angle|perspective)(?: of| from)?|(?:view|camera|viewpoint) (?:on|at|to)|"
        r"zoom (?:in )?(?:on|to|into|towards?)|cent(?:er|re) (?:on|the view on|my view on)|look (?:over )?(?:at|towards?)|"
        r"go to (?:the )?view (?:of|at))\b)",
        t,
    )
    if m is None:
        return None
    if re.search(r"\b(?:robot|send|drive)\b", t[: m.start()]):
        return None
    if _VISUAL.search(t) and not re.search(r"\b(?:view|camera|viewpoint|zoom|focus|teleport)\b", t):
        return None  # "can you see any damage on the door": a visual question
    rest = t[m.end() :].strip(" ,")
    coords = _coordinates(rest, ctx.scene.bounds.floor_z)
    if coords is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"point": list(coords)})
    res = _target(ctx, rest or None)
    if res.single is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"object_id": res.single})
    if not res.ids and res.point is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"point": list(res.point)})
    return _clarify_target(ctx, res, "look at")


_MISSION_CUES: tuple[tuple[str, str], ...] = (
    (
        "reinspect",
        r"\b(?:reinspect|rescan|rescanning|reobserve|remap|revisit|re ?capture|scan (?:\w+ )*again|look again at|"
        r"inspect (?:\w+ )*again|get (?:more|better|new) (?:views|images|data|coverage|scans?)|improve (?:the )?(?:reconstruction|quality|scan|map|coverage)|"
        r"(?:refresh|update) (?:the )?(?:scan|reconstruction|views?))\b",
    ),
    (
        "patrol",
        r"\b(?:patrol|make (?:the )?rounds|do (?:a )?rounds?|tour|circuit|sweep|visit (?=.*(?:,|\band\b|\bthen\b)))\b",
    ),
    (
        "inspect",
        r"\b(?:inspect|examine|check out|take a (?:closer )?look at|have a (?:closer )?look at|scan|survey|investigate|check on|"
        r"(?:run|do|perform|start|carry out) an? (?:inspection|examination|survey) (?:of|on)|inspection of)\b",
    ),
    ("approach", r"\b(?:approach|get close to|get closer to|move closer to|go closer to|move up to)\b"),
)


def _quality_targets(ctx: RuleContext) -> list[int]:
    bad = []
    for o in ctx.scene.active_objects:
        p = o.quality.psnr_db
        if (p is not None and p < 22.0) or o.coverage < 0.5:
            bad.append((p if p is not None else -1.0, o.id))
    return [i for _p, i in sorted(bad)]


def _mission(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    for name, cue in _MISSION_CUES:
        m = re.search(cue, t)
        if m is None:
            continue
        if name == "inspect" and re.search(r"\b(?:quality|reconstruction) report\b", t):
            return None
        if re.match(r"^(?:what|which|how|where|is|are|does|do)\b", t) and name != "patrol":
            continue
        rest = t[m.end() :].strip(" ,")
        if re.search(r"\bagain$", m.group(0)):  # "scan the door again": the target sits inside the cue
            rest = (re.sub(r"^(?:scan|inspect)\s+|\s*again$", "", m.group(0)) + " " + rest).strip()
        rest = re.sub(r"^(?:again|the area around|around)\s+", "", rest)
        rest = re.sub(r"\b(?:again|for me|with the robot|using the robot)\b", " ", rest).strip()
        if name in {"reinspect", "inspect"} and re.search(
            r"\b(?:poorly|badly|low quality|blurry|bad|worst|incomplete|under ?scanned|not well|poor|low coverage|weak)\b",
            rest,
        ):
            bad = _quality_targets(ctx)
            if re.search(r"\b(?:worst|most blurry|lowest)\b", rest):
                bad = bad[:1]
            if not bad:
                return ClarifyDecision(
                    question="No object is below the quality threshold. Which object?",
                    reason=ClarifyReason.MISSING_ARGUMENT,
                )
            return MissionDecision(
                name="reinspect" if name == "reinspect" else name, arguments={"target_ids": bad}
            )  # type: ignore[arg-type]
        if name == "patrol":
            rest = re.sub(r"^(?:(?:the )?(?:room|area|map|scene|place|house|office)\b\s*)", "", rest)
            rest = re.sub(
                r"^(?:between|along|around|over|past|through|visiting|via|covering|among)\s+", "", rest
            )
        parts = _split_id_runs([p for p in re.split(r",|\band then\b|\band\b|\bthen\b", rest) if p.strip()])
        if (
            parts
            and re.fullmatch(r"\s*(?:it|this|that|this one|that one|them)\s*", parts[0])
            and not ctx.linker.deixis().ids
        ):
            earlier = ctx.linker.resolve(_clean_np(t[: m.start()]))
            if earlier.single is not None:  # "the sofa looks blurry, can you rescan it?"
                return MissionDecision(name=name, arguments={"target_ids": [earlier.single]})  # type: ignore[arg-type]
        if not parts:
            d = ctx.linker.deixis()
            if d.ids:
                return MissionDecision(name=name, arguments={"target_ids": list(d.ids)})  # type: ignore[arg-type]
            return ClarifyDecision(
                question=f"Which object{'s' if name == 'patrol' else ''} should the robot {name}?",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
        ids: list[int] = []
        for part in parts:
            every = bool(re.search(r"\b(?:all|every|each|both)\b", part))
            res = ctx.linker.resolve(_clean_np(part), want_single=name != "patrol" and not every)
            if not res.ids or (res.ambiguous and name != "patrol" and not every):
                return _clarify_target(ctx, res, name)
            ids.extend(i for i in res.ids if i not in ids)
        return MissionDecision(name=name, arguments={"target_ids": ids})  # type: ignore[arg-type]
    return None


_GO = (
    r"\b(?:go|goes|move|drive|walk|head|navigate|travel|run|roll|proceed|come|get|return|bring (?:the robot|yourself|it)|send (?:the robot|it|him|her|yourself)|"
    r"take (?:the robot|yourself)|park|position (?:yourself|the robot)|back)\b"
)


def _relative_point(ctx: RuleContext, t: str) -> Vec3 | None:
    """ "go 2 metres forward" / "move back 50 cm" / "one metre to the left": a floor point from the robot's pose."""
    m = re.search(
        r"\b(\d+(?:\.\d+)?) ?(m|cm|mm|meters?|metres?|centimet(?:er|re)s?|feet|ft|foot)\b\s*(?:to the |towards the )?"
        r"(forwards?|ahead|straight|back(?:wards?)?|left|right)\b",
        t,
    ) or re.search(
        r"\b(forwards?|ahead|straight|back(?:wards?)?|left|right)\b(?: by)?\s*(\d+(?:\.\d+)?) ?(m|cm|mm|meters?|metres?|centimet(?:er|re)s?|feet|ft|foot)\b",
        t,
    )
    robot = ctx.scene.robot
    if m is None or robot is None:
        return None
    if m.group(1)[0].isdigit():
        val, unit, way = float(m.group(1)), m.group(2), m.group(3)
    else:
        way, val, unit = m.group(1), float(m.group(2)), m.group(3)
    found = lengths(f"{val} {unit}")
    dist = found[0][0] if found else val
    yaw = robot.yaw + {"l": math.pi / 2, "r": -math.pi / 2, "b": math.pi}.get(way[0], 0.0)
    x, y, _ = robot.position
    return (round(x + dist * math.cos(yaw), 3), round(y + dist * math.sin(yaw), 3), ctx.scene.bounds.floor_z)


def _navigate(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = re.search(_GO, t)
    if m is None:
        return None
    if re.match(r"^(?:what|which|how|where|why|who|is|are|does|do)\b", t) and not re.match(
        r"^(?:can|could|would)\b", t
    ):
        return None
    rest = t[m.end() :].strip(" ,")
    rest = re.sub(
        r"^(?:the robot|robot|yourself|it|back|over|on|ahead|straight|right|directly|quickly|slowly)\s+",
        "",
        rest,
    )
    rest = re.sub(
        r"^(?:to|towards|toward|into|in front of|next to|up to|over to|near|by|in|at|onto)\s+", "", rest
    )
    stand = _standoff(t)
    rest = re.sub(r"\b(?:and )?(?:stay|keep|stop|remain|hold)\b.*$", "", rest).strip(" ,")
    rest = re.sub(r"\b(?:with|at) (?:a )?(?:standoff|distance|clearance) of .*$", "", rest).strip(" ,")
    rest = re.sub(
        r"\b\d+(?:\.\d+)? (?:m|cm|mm|meters?|metres?|centimet(?:er|re)s?|feet|ft)\b (?:away )?(?:from )?",
        "",
        rest,
    ).strip(" ,")
    args: dict[str, Any] = {}
    rel = _relative_point(ctx, t)
    if rel is not None:
        return ToolCallDecision(name="navigate_to", arguments={"point": list(rel)})
    coords = _coordinates(rest, ctx.scene.bounds.floor_z)
    if coords is not None:
        args["point"] = list(coords)
    else:
        place = _place(ctx, rest)
        if place is not None:
            args["place"] = place
        elif not rest or re.fullmatch(
            r"(?:there|here|that (?:spot|point|place|location)|this (?:spot|point|place|location)|the (?:spot|point|place|location)(?: i am (?:pointing|looking) at)?|where i am pointing|where i point)",
            rest,
        ):
            d = ctx.linker.deixis()
            if d.point is not None and (
                not d.ids or re.search(r"\b(?:there|here|spot|point|place|location|where)\b", rest or "there")
            ):
                if d.ids and ctx.grounded.source in {"ray", "selection"}:
                    args["object_id"] = d.ids[0]  # the ray hit an object: its surface is no floor goal
                else:
                    args["point"] = list(d.point)
            elif d.single is not None:
                args["object_id"] = d.single
            else:
                return RefuseDecision(
                    reason="I need a target before the robot moves: point at it or name it.",
                    policy="no_target",
                )
        else:
            res = ctx.linker.resolve(_clean_np(rest))
            if res.single is not None:
                args["object_id"] = res.single
            elif not res.ids and res.point is not None:
                args["point"] = list(res.point)
            else:
                if res.source == "none" and not res.unknown_word:
                    if re.search(r"\b(?:this|that|it|there|here|pointing|point|selected)\b", rest):
                        return RefuseDecision(
                            reason="I need a target before the robot moves: point at it or name it.",
                            policy="no_target",
                        )
                    return None
                return _clarify_target(ctx, res, "go to")
    if stand is not None:
        args["standoff_m"] = stand
    return ToolCallDecision(name="navigate_to", arguments=args)


def _thresholds(t: str) -> dict[str, float]:
    """PSNR / coverage bounds stated in the text: "psnr below 20 db", "coverage over 40%", "covered less than 0.5"."""
    out: dict[str, float] = {}
    cmp_ = r"(below|under|less than|lower than|smaller than|at most|above|over|more than|greater than|higher than|at least)"
    for m in re.finditer(cmp_ + r" (\d+(?:\.\d+)?) ?(db|decibels?|%|percent)?", t):
        word, val, unit = m.group(1), float(m.group(2)), m.group(3) or ""
        above = word in {"above", "over", "more than", "greater than", "higher than", "at least"}
        before = t[max(0, m.start() - 40) : m.start()]
        if unit.startswith(("db", "decibel")) or (
            not unit and re.search(r"\b(?:psnr|quality)\b[^,]*$", before) and val > 1.5
        ):
            out["min_quality_db" if above else "max_quality_db"] = val
        elif unit in {"%", "percent"} or (
            not unit and val <= 1.0 and re.search(r"\bcover\w*\b[^,]*$", before)
        ):
            out["min_coverage" if above else "max_coverage"] = val / 100.0 if unit else val
    return out


def _quality(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    one = re.search(
        r"\b(?:psnr|quality|coverage|reconstruction)\b (?:of|for|on) (.+)$|"
        r"\bhow (?:well|good|badly) (?:is|are|was|has) (.+?) (?:been )?(?:reconstructed|mapped|scanned|covered|captured|rendered)\b|"
        r"^(?:is|was) (.+?) (?:well|badly|poorly|properly) (?:reconstructed|mapped|scanned|covered|captured)\b",
        t,
    )
    if one:
        phrase = next(g for g in one.groups() if g)
        if not re.search(r"\b(?:objects|things|items|scene|map|room|everything|all)\b", phrase):
            res = ctx.linker.resolve(_clean_np(phrase))
            if res.single is not None:
                return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
            if res.ids or res.label:
                return _clarify_target(ctx, res, "report on")
    if re.search(
        r"\b(?:sort(?:ed)?|order(?:ed)?|rank(?:ed)?) by (?:quality|psnr|coverage)\b|\bby (?:quality|psnr)\b",
        t,
    ):
        return None
    sup = re.search(
        r"\b(?:(?:the )?(lowest|worst|poorest|weakest|least|smallest|highest|best|most|biggest|largest) "
        r"(psnr|quality|coverage|rendering|reconstruction|reconstructed|covered|scanned|mapped|blurry|detailed))\b",
        t,
    )
    if sup and _QUALITY_SUPERLATIVE_AS_LIST:
        low = (
            sup.group(1) in {"lowest", "worst", "poorest", "weakest", "least", "smallest"}
            or sup.group(2) == "blurry"
        )
        key = "coverage" if sup.group(2) in {"coverage", "covered", "scanned", "mapped"} else "quality"
        if low:
            n = re.search(r"\b(\d+)\b", t)
            la0: dict[str, Any] = {"sort_by": key, "limit": int(n.group(1)) if n else 1}
            h0 = ctx.linker.index.match(t[: sup.start()] + " " + t[sup.end() :])
            if h0 is not None:
                la0 = {"label": ctx.linker._label_of(h0[0], []), **la0}
            return ToolCallDecision(name="list_objects", arguments=la0)
    thresholds = _thresholds(t)
    if thresholds and re.search(r"\b(?:coverage|covered|psnr|db|decibels?)\b", t):
        head = re.split(r"\b(?:with|whose|that have|having|where|below|under|above|over)\b", t)[0]
        hl = ctx.linker.index.match(head)
        only_max = not any(k.startswith("min") for k in thresholds)
        if (
            only_max
            and hl is None
            and (re.search(r"\breport\b", t) or not re.match(r"^(?:list|enumerate|sort)\b", t))
        ):
            # "which objects are below 20 db": the quality report with that threshold
            qa = {("max_psnr_db" if k == "max_quality_db" else k): v for k, v in thresholds.items()}
            return ToolCallDecision(name="quality_report", arguments=qa)
        la: dict[str, Any] = {}
        if hl is not None:
            la["label"] = ctx.linker._label_of(hl[0], [])
        la.update(thresholds)
        return ToolCallDecision(name="list_objects", arguments=la)
    if re.search(
        r"\bhow (?:good|well|bad|accurate|complete)\b.*\b(?:reconstruct\w*|map|mapped|scan\w*|quality|rendering)\b|"
        r"\b(?:need|needs|require|requires|want|could use)\b.*\b(?:scanning|rescanning|rescan|more views|revisit\w*|another scan)\b",
        t,
    ):
        return ToolCallDecision(name="quality_report", arguments={})
    if not re.search(
        r"\b(?:quality|psnr|poorly|badly|blurry|blurred|fuzzy|low detail|incomplete|under ?scanned|"
        r"not (?:well )?(?:scanned|mapped|reconstructed|captured|covered)|(?:poor|low|bad|weak) (?:coverage|reconstruction|scan|detail)|"
        r"need(?:s)? (?:a )?(?:rescan|reinspect|more views|another look|better scan)|worst reconstructed|reconstructed worst)\b",
        t,
    ):
        return None
    args: dict[str, Any] = {}
    db = re.search(r"(\d+(?:\.\d+)?) ?(?:db|decibels?)\b", t)
    cov = re.search(r"(\d+(?:\.\d+)?) ?(?:%|percent)", t)
    explicit_list = re.search(
        r"^(?:list|show|give|find|get|which objects have|objects with)\b", t
    ) and re.search(r"\b(?:below|under|less than|lower than|above|over|more than|at least|at most)\b", t)
    if explicit_list and (db or cov) and not re.search(r"\breport\b", t):
        la = {}
        above = re.search(r"\b(?:above|over|more than|at least|higher than|greater than)\b", t)
        if db:
            la["min_quality_db" if above else "max_quality_db"] = float(db.group(1))
        if cov:
            la["min_coverage" if above else "max_coverage"] = float(cov.group(1)) / 100.0
        return ToolCallDecision(name="list_objects", arguments=la)
    if db:
        args["max_psnr_db"] = float(db.group(1))
    if cov:
        args["max_coverage"] = float(cov.group(1)) / 100.0
    lim = re.search(
        r"\b(?:top|worst|first|bottom|lowest) (\d+)\b|\b(\d+) (?:worst|lowest|most blurry|poorest|objects|things|items)\b",
        t,
    )
    if lim:
        args["limit"] = int(lim.group(1) or lim.group(2))
    return ToolCallDecision(name="quality_report", arguments=args)


def _summary(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if re.search(
        r"\b(?:summary|summari[sz]e|overview|recap|rundown)\b|\bwhat (?:have|did) you (?:mapped|map|seen|see|found|scanned|discovered)\b|"
        r"\bwhat (?:is|do you see|can you see|have you (?:mapped|seen|found)|is there|objects are there)\b(?: (?:all|everything))? ?(?:in|around) (?:the |this )?(?:scene|room|map|area|space|environment|house|office|place)\b|"
        r"\bdescribe (?:the |this )?(?:scene|room|map|area|space|environment|surroundings)\b|"
        r"\b(?:state|status) of the (?:map|scene)\b|\bhow (?:big|large) is the (?:map|scene|room)\b|"
        r"\bhow many objects (?:are there )?(?:in total|altogether|overall|in the (?:map|scene|room))\b|\bwhat is in here\b|\bwhat is around (?:me|us)\b|"
        r"\bwhat (?:do we|do you|have we) (?:have|got) (?:here|in (?:the|this) (?:room|map|scene))\b",
        t,
    ):
        return ToolCallDecision(name="scene_summary", arguments={})
    return None


def _relation_holds(relation: str, a: SceneObject, b: SceneObject) -> bool:
    """Whether ``a`` stands in ``relation`` to ``b`` (a coarse geometric check used to pick a reference)."""
    if relation == "on":
        return _on(a, b)
    if relation == "under":
        return _on(b, a)
    if relation == "near":
        return math.dist(a.centroid, b.centroid) < 1.5
    return False


# conventions where two tools could answer (measured, see docs/router.md)
_SUPERLATIVE_AS_LIST = (
    True  # "which chair is closest to me": spatial_query nearest (True: list_objects limit 1)
)
_QUALITY_SUPERLATIVE_AS_LIST = True  # "the object with the lowest coverage": list_objects sorted, limit 1

_POV = re.compile(
    r"\s*,?\s*\b(?:from my (?:point of view|perspective|side|position|viewpoint)|from where i (?:stand|am)|as i see it|"
    r"from my view|(?:as )?seen from (?:me|here)|from the robot'?s? (?:point of view|perspective|view|viewpoint))\b"
)


def _spatial(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    lk = ctx.linker
    pov = _POV.search(t)
    pov_operator = pov is not None and "robot" not in pov.group(0)
    if pov is not None:
        t = (t[: pov.start()] + t[pov.end() :]).strip(" ,")
    # distance between two things
    m = (
        None
        if re.search(r"\b(?:by|in order of|ordered by|sorted by|sort by) distance\b", t)
        else re.search(
            r"\b(?:how far|distance|how many (?:meters|metres|m))\b.*?\b(?:between|from|is|to)\b\s*(.+?)\s*\b(?:and|from|to)\b\s*(.+)$",
            t,
        )
        or re.search(r"\bhow far apart (?:are|is)\s*(.+?)\s*\band\b\s*(.+)$", t)
    )
    if m:
        a, b = lk.resolve(_clean_np(m.group(1))), lk.resolve(_clean_np(m.group(2)))
        if a.single is not None and b.single is not None:
            return ToolCallDecision(
                name="spatial_query",
                arguments={"relation": "distance", "target_id": a.single, "second_id": b.single},
            )
        bad = a if a.single is None else b
        return _clarify_target(ctx, bad, "measure from")
    m = re.search(r"\bbetween\b\s*(.+?)\s*\band\b\s*(.+)$", t)
    if m and re.search(
        r"\b(?:what|which|anything|objects?|things?|is there|list|show|find)\b", t[: m.start()]
    ):
        a, b = lk.resolve(_clean_np(m.group(1))), lk.resolve(_clean_np(m.group(2)))
        if a.single is not None and b.single is not None:
            args: dict[str, Any] = {"relation": "between", "target_id": a.single, "second_id": b.single}
            return ToolCallDecision(name="spatial_query", arguments=args)
        return _clarify_target(ctx, a if a.single is None else b, "")
    # "which chair is nearest the door", "what is the closest object to the robot"
    m = re.search(r"\b(nearest|closest|farthest|furthest)\b(?: (?:to|from))?\s*(.*)$", t)
    np_first = ctx.linker.index.match(" ".join(t.split()[:3])) is not None and not re.match(
        r"^(?:go|drive|move|navigate|head|inspect|approach|patrol|highlight|look|remember|forget|describe)\b",
        t,
    )
    if (m and (re.match(r"^(?:what|which|where|find|show|tell|give|is|name|the|a)\b", t) or np_first)) or (
        m and re.match(r"^(?:nearest|closest|farthest|furthest)", t)
    ):
        assert m is not None
        relation = "nearest" if m.group(1) in {"nearest", "closest"} else "farthest"
        head = t[: m.start()]
        tail = m.group(2)
        label_hit = lk.index.match(head) or None
        # "the closest chair to the door": the class word follows the superlative
        if label_hit is None and tail:
            th = lk.index.match(tail)
            if th is not None:
                toks = tail.split()
                after = " ".join(toks[th[3] :])
                after = re.sub(r"^(?:to|from|is|of)\s+", "", after)
                label_hit, tail = th, after
        args = {"relation": relation}
        if label_hit is not None and not re.search(
            r"\b(?:object|thing|item)s?\b", " ".join(head.split()[-2:])
        ):
            args["label"] = (
                sorted(label_hit[0])[0] if len(label_hit[0]) == 1 else lk._label_of(label_hit[0], [])
            )
        tail = re.sub(
            r"^(?:(?:object|thing|item|one)s?\b\s*)?(?:(?:to|from|is|of)\s+)?", "", tail or ""
        ).strip()
        if tail and not re.fullmatch(
            r"(?:me|us|the robot|robot|you|here|my position|where i am|the operator)", tail
        ):
            ref = lk.resolve(_clean_np(tail))
            if ref.single is not None:
                args["target_id"] = ref.single
            elif ref.ids or ref.unknown_word or ref.label:
                return _clarify_target(ctx, ref, "")
        else:
            who = "operator" if re.search(r"\b(?:me|us|my|here|where i am|operator)\b", tail) else "robot"
            count = re.search(
                r"\b(\d+) (?:\w+ )?(?:nearest|closest|farthest|furthest)\b|\b(?:nearest|closest|farthest|furthest) (\d+)\b",
                t,
            )
            if relation == "nearest" and (count or _SUPERLATIVE_AS_LIST):
                la: dict[str, Any] = {}
                if "label" in args:
                    la["label"] = args["label"]
                la.update(
                    {
                        "sort_by": "distance",
                        "reference": who,
                        "limit": int(count.group(1) or count.group(2)) if count else 1,
                    }
                )
                return ToolCallDecision(name="list_objects", arguments=la)
            if who == "operator":
                args["viewpoint"] = "operator"
        return ToolCallDecision(name="spatial_query", arguments=args)
    rel_cues: tuple[tuple[str, str], ...] = (
        ("on", r"\b(?:on top of|on|sitting on|lying on|placed on|resting on)\b"),
        ("under", r"\b(?:under|underneath|beneath|below)\b"),
        ("left_of", r"\b(?:to the left of|left of|on the left of|left side of)\b"),
        ("right_of", r"\b(?:to the right of|right of|on the right of|right side of)\b"),
        (
            "near",
            r"\b(?:near|next to|close to|around|beside|by|nearby|in the vicinity of|within \d+(?:\.\d+)? \w+ of|adjacent to)\b",
        ),
    )
    inverse = re.match(
        r"^(?:what|which \w+) (?:is|are) (.+?) (next to|near|beside|close to|by|sitting on|standing on|on top of|on|under|underneath|below)$",
        t,
    )
    if inverse:  # "what is the lamp next to": the lamp is the subject; ask what is near it
        subj = lk.resolve(_clean_np(inverse.group(1)))
        if subj.single is not None:
            rel_ = (
                "near"
                if inverse.group(2) in {"next to", "near", "beside", "close to", "by"}
                else (
                    "under" if inverse.group(2) in {"on", "on top of", "sitting on", "standing on"} else "on"
                )
            )
            return ToolCallDecision(
                name="spatial_query", arguments={"relation": rel_, "target_id": subj.single}
            )
    yes_no = re.match(
        r"^(?:is|are) (?:there )?(?:the |a |an |any |some )?(.+?) (on top of|on|under|underneath|below|beneath|near|next to|"
        r"close to|beside|by|left of|to the left of|right of|to the right of) (.+)$",
        t,
    )
    if yes_no:
        ref = lk.resolve(_clean_np(yes_no.group(3)))
        word = yes_no.group(2)
        rel_ = (
            "on"
            if word in {"on", "on top of"}
            else "under"
            if word in {"under", "underneath", "below", "beneath"}
            else "left_of"
            if "left" in word
            else "right_of"
            if "right" in word
            else "near"
        )
        subj_yn = lk.resolve(_clean_np(yes_no.group(1)))
        if ref.single is None and ref.ambiguous and subj_yn.single is not None:
            s_obj = ctx.scene.object(subj_yn.single)
            fits = [
                i
                for i in ref.ids
                if s_obj is not None
                and (c := ctx.scene.object(i)) is not None
                and _relation_holds(rel_, s_obj, c)
            ]
            if len(fits) == 1:
                ref = Resolved(ids=fits, label=ref.label, source="label")
        if ref.single is not None:
            args_yn: dict[str, Any] = {"relation": rel_, "target_id": ref.single}
            hit_yn = lk.index.match(yes_no.group(1))
            if hit_yn is not None:
                args_yn["label"] = lk._label_of(hit_yn[0], [])
            if pov_operator and rel_ in {"left_of", "right_of"}:
                args_yn["viewpoint"] = "operator"
            return ToolCallDecision(name="spatial_query", arguments=args_yn)
    if (
        not re.match(
            r"^(?:what|which|is there|are there|anything|list|show|find|tell|give|objects?|things?|how many|name|any)\b",
            t,
        )
        and not np_first
    ):
        return None
    t = re.sub(
        r"\b(?:sorted|ordered|ranked|sort|order|rank)? ?by (?:quality|psnr|distance|name|label|coverage|size|id)\b.*$",
        "",
        t,
    ).strip()
    for relation, cue in rel_cues:
        m = re.search(cue, t)
        if m is None:
            continue
        rest = t[m.end() :].strip(" ,")
        if not rest:
            continue
        ref = lk.resolve(_clean_np(rest))
        if ref.single is None and ref.ambiguous and relation in {"on", "under", "near"}:
            subj = lk.resolve(_clean_np(t[: m.start()]))  # "the cup on the table": the table the cup is on
            s_obj = ctx.scene.object(subj.single) if subj.single is not None else None
            if s_obj is not None:
                fits = [
                    i
                    for i in ref.ids
                    if (c := ctx.scene.object(i)) is not None and _relation_holds(relation, s_obj, c)
                ]
                if len(fits) == 1:
                    ref = Resolved(ids=fits, label=ref.label, source="label")
        if ref.single is None:
            if not ref.ids and not ref.label and not ref.unknown_word and ref.source == "none":
                continue
            return _clarify_target(ctx, ref, "")
        args = {"relation": relation, "target_id": ref.single}
        head = t[: m.start()]
        hh = lk.index.match(head)
        if hh is not None:
            args["label"] = lk._label_of(hh[0], [])
        if relation == "near":
            for val, _s, _e in lengths(t):
                args["radius_m"] = round(val, 4)
                break
        if relation in {"left_of", "right_of"} and (pov_operator or re.search(r"\b(?:my|me|i)\b", t)):
            args["viewpoint"] = "operator"
        return ToolCallDecision(name="spatial_query", arguments=args)
    return None


_VISUAL = re.compile(
    r"\b(?:colou?r|colou?red|look like|looks like|appearance|shape|material|made of|texture|pattern|written|say|says|"
    r"text on|label on|logo|open|closed|shut|broken|damaged|dirty|clean|empty|full|on or off|turned on|switched on|lit|"
    r"condition|state of the|leaking|what kind of|what type of|what brand|wooden|metal|plastic|glass|see in|visible|"
    r"picture show|in the image|in this view|can you see|do you see|what am i looking at|holding|wearing|read|"
    r"damage|scratch\w*|crack\w*|dent\w*|stain\w*|rust\w*|light on|lights on|plugged in)\b"
)


def _visual(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not _VISUAL.search(t):
        return None
    if not re.match(
        r"^(?:what|which|is|are|does|do|can|could|how|tell|describe|any|has|have|read|look|see|check|spot|notice)\b",
        t,
    ):
        return None
    args: dict[str, Any] = {"question": ctx.raw.strip()}
    res = None
    m = re.search(r"\b(?:of|on|is|are|does|do|about|in) (?:the |this |that |it)(.*)$", t)
    if re.search(r"\b(?:this|that|it)\b", t):
        d = ctx.linker.deixis()
        if d.single is not None:
            res = d
    if res is None:
        cand = ctx.linker.resolve(_clean_np(t))
        if cand.single is not None:
            res = cand
        elif cand.ambiguous and cand.ids:
            return _clarify_target(ctx, cand, "ask about")
    _ = m
    if res is not None and res.single is not None:
        args["object_id"] = res.single
    return ToolCallDecision(name="answer_visual_question", arguments=args)


def _plural_class(ctx: RuleContext, phrase: str) -> str | None:
    """The scene label of a plural class phrase ("the chairs", "tables"), or None."""
    hit = ctx.linker.index.match(phrase)
    if hit is None:
        return None
    toks = phrase.split()[hit[2] : hit[3]]
    if not toks or toks[-1] == singular(toks[-1]):
        return None
    return ctx.linker._label_of(hit[0], [])


def _list(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    wh = re.match(
        r"^(?:what|which|any) ([a-z ]+?) (?:are there|do (?:we|you|i) (?:have|see)|are (?:in|on|around|here|visible|mapped)|"
        r"exist|can you see|have you (?:found|seen|mapped)|did you (?:find|see|map)|are in the (?:room|map|scene))\b",
        t,
    )
    if wh:
        lab = _plural_class(ctx, wh.group(1))
        if lab is not None:
            return ToolCallDecision(name="list_objects", arguments={"label": lab})
    bare = re.fullmatch(
        r"(?:give me |get me |show me |show |list )?(?:the |all |all the |every |each )?([a-z ]+?)", t
    )
    if bare and len(bare.group(1).split()) <= 3:
        lab = _plural_class(ctx, bare.group(1))
        if lab is not None and ctx.linker.index.match(bare.group(1)) is not None:
            return ToolCallDecision(name="list_objects", arguments={"label": lab})
    if re.fullmatch(r"(?:the |an |full |complete )?(?:inventory|object list|list of objects)", t):
        return ToolCallDecision(name="list_objects", arguments={})
    if not re.search(
        r"\b(?:list|enumerate|how many|count|number of|show (?:me )?(?:all|every|the)|which (?:objects|things|items)|what (?:objects|things|items)|"
        r"all (?:the )?\w+s\b|are there any|is there any|give me (?:all|every|a list)|sort|sorted|ordered|every)\b",
        t,
    ):
        return None
    args: dict[str, Any] = {}
    scope = re.sub(r"\b(?:closest|nearest|farthest|furthest)\b.*$", "", t)
    scope = re.sub(r"\b(?:to|from) (?:me|us|the robot|robot|you)\b", "", scope)
    hit = ctx.linker.index.match(scope or t)
    if hit is not None:
        args["label"] = ctx.linker._label_of(hit[0], [])
    elif re.search(r"\b(?:how many|list|are there any|is there any|count)\b", t):
        m = re.search(r"\b(?:how many|list|are there any|is there any|count)\b(.*)$", t)
        label = _unknown_class_word(m.group(1) if m else "")
        if label and singular(label.split()[-1]) not in KNOWN_CLASSES and label not in KNOWN_CLASSES:
            return NoCallDecision(reply="I can only count and list objects in the map.")
        if label:
            args["label"] = label
    if re.search(r"\b(?:closest|nearest|distance|by distance|nearest first|closest first)\b", t):
        args["sort_by"] = "distance"
        args["reference"] = "operator" if re.search(r"\b(?:me|my|i am)\b", t) else "robot"
    elif re.search(r"\b(?:by|sorted by|ordered by|order of|sort by) (?:quality|psnr)\b", t):
        args["sort_by"] = "quality"
    elif re.search(r"\b(?:by|sorted by|ordered by|order of|sort by) coverage\b", t):
        args["sort_by"] = "coverage"
    elif re.search(
        r"\b(?:by|sorted by|ordered by|alphabetical(?:ly)?|sort by) (?:label|name)\b|\balphabetical", t
    ):
        args["sort_by"] = "label"
    lim = re.search(
        r"\b(?:first|top|closest|nearest|only|up to|at most|limit(?: to)?) (\d+)\b|\b(\d+) (?:closest|nearest|objects|things|items)\b",
        t,
    )
    if lim:
        args["limit"] = int(lim.group(1) or lim.group(2))
    m = re.search(r"\bin (?:the )?([a-z]+(?: [a-z]+)?)$", t)
    if m:
        place = _place(ctx, m.group(1))
        if place is not None:
            args["region"] = place
    return ToolCallDecision(name="list_objects", arguments=args)


_NOT_CLASS = {
    "objects", "things", "items", "object", "thing", "item", "of", "are", "is", "do", "there", "everything",
    "the", "a", "an", "all", "any", "me", "every", "each", "we", "you", "i", "have", "has", "here", "in", "on",
    "closest", "nearest", "first", "top", "with", "by", "sorted", "that", "which", "what", "see", "can",
}  # fmt: skip


def _unknown_class_word(rest: str) -> str | None:
    """A class word the map does not know ("how many pianos are there" -> "piano"), or None."""
    words: list[str] = []
    for w in rest.split():
        if w in {
            "with",
            "by",
            "on",
            "near",
            "sorted",
            "closest",
            "nearest",
            "to",
            "from",
            "farthest",
            "ordered",
            "in",
            "inside",
            "around",
            "at",
            "within",
            "here",
        }:
            break
        if w in {"are", "is", "there", "do", "does"}:
            if words:
                break
            continue
        if w in _NOT_CLASS or w.replace(".", "").isdigit():
            continue
        words.append(w)
        if len(words) == 2:
            break
    return singular_phrase(" ".join(words)) if words else None


def _show(ctx: RuleContext) -> Decision | None:
    """ "show me the lamp" (one object): move the view to it; "show me all chairs" stays a listing."""
    m = re.match(
        r"^(?:show|point out|indicate) (?:me |us )?(?:the |this |that |where the )?(.+?)(?: is)?$", ctx.text
    )
    if m is None or re.search(r"\b(?:all|every|each|how many|list|objects|things|items)\b", ctx.text):
        return None
    res = ctx.linker.resolve(_clean_np(m.group(1)))
    if res.single is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"object_id": res.single})
    return None


def _describe(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = re.search(
        r"\b(?:describe|tell me (?:more |everything |all |something |anything )?about|details (?:of|on|about|for)|info(?:rmation)? (?:on|about|for)|"
        r"what (?:is|are) (?:this|that|it|these|those)\b|what do you know about|give me (?:the )?details|"
        r"more about|what is (?:object|item|id|number) \d+|what is #\d+|properties of|stats (?:of|for|on)|"
        r"what is (?:the )?(?:object|thing|item|one)(?: that)? (?=i am (?:pointing|looking|aiming) at))",
        t,
    )
    if m is None:
        return None
    rest = t[m.end() :].strip(" ,")
    if m.group(0).startswith("what") and re.search(r"\b(?:this|that|it|these|those)$", m.group(0)):
        rest = m.group(0).split()[-1] + (" " + rest if rest else "")
    if m.group(0).startswith(("what is object", "what is item", "what is id", "what is number", "what is #")):
        rest = m.group(0)[len("what is ") :]
    res = _target(ctx, rest or None)
    if res.single is not None:
        return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
    return _clarify_target(ctx, res, "describe")


def _find(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = re.search(
        r"\b(?:find|where is|where are|where can i find|where did|locate|search(?: for)?|look for|look up|is there an?|are there|"
        r"do we have|do you see an?|have you seen|spot|seek|any sign of|show me where|where|which one is|got an?)\b",
        t,
    )
    if m is None:
        return None
    rest = t[m.end() :].strip(" ,")
    rest = re.sub(
        r"\b(?:in the (?:map|scene|room)|around here|anywhere|for me|located|placed|go)\b", " ", rest
    )
    rest = re.sub(r"^(?:me |us )", "", rest).strip()
    q = _query_text(rest)
    if not q or q in {"it", "this", "that", "they", "them"}:
        d = ctx.linker.deixis()
        if d.single is not None:
            return ToolCallDecision(name="describe_object", arguments={"object_id": d.single})
        return ClarifyDecision(question="What should I look for?", reason=ClarifyReason.MISSING_ARGUMENT)
    hit = ctx.linker.index.match(rest)
    plural = bool(re.search(r"\b(?:all|every|each)\b|\bwhere are\b|\bare there\b", t)) or (
        hit is not None and any(w != singular(w) for w in rest.split()[hit[2] : hit[3]])
    )
    if hit is not None and plural and len(_clean_np(rest).split()) <= 4:
        return ToolCallDecision(name="list_objects", arguments={"label": ctx.linker._label_of(hit[0], [])})
    return ToolCallDecision(name="find_objects", arguments={"query": q[:200]})


_INTENTS: tuple[Callable[[RuleContext], Decision | None], ...] = (
    _forget,
    _recall,
    _remember,
    _mission_status,
    _highlight,
    _mission,
    _quality,
    _viewpoint,
    _summary,
    _navigate,
    _describe,
    _spatial,
    _visual,
    _show,
    _list,
    _find,
)


def rules_route(ctx: RuleContext) -> Decision:
    """Parse ``ctx.raw`` into a decision (``ctx.text`` is filled here)."""
    norm = normalize(ctx.raw)
    ctx.text = strip_request(norm)
    if not ctx.text:
        return NoCallDecision(reply="I'm listening.")
    if SMALL_TALK.search(ctx.text) and ctx.linker.index.match(ctx.text) is None:
        return NoCallDecision(reply=_small_talk_reply(ctx.text))
    for intent in _INTENTS:
        d = intent(ctx)
        if d is not None:
            return d
    hit = ctx.linker.index.match(ctx.text)
    if hit is not None:
        res = ctx.linker.resolve(ctx.text)
        if res.single is not None and len(ctx.text.split()) <= 4:
            return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
        return ToolCallDecision(name="find_objects", arguments={"query": _query_text(hit[1])})
    if re.search(r"\b(?:robot|map|scene|object|objects|mission|camera|view)\b", ctx.text):
        return ClarifyDecision(
            question="I did not understand that. You can ask about objects, the map, or send the robot somewhere.",
            reason=ClarifyReason.NOT_UNDERSTOOD,
        )
    return NoCallDecision(reply=_small_talk_reply(ctx.text))


def _small_talk_reply(text: str) -> str:
    if re.search(r"\b(?:thanks?|thank you|cheers)\b", text):
        return "You're welcome."
    if re.search(r"^(?:hi|hello|hey|good (?:morning|afternoon|evening))\b", text):
        return "Hello. Ask me about the map or send the robot somewhere."
    if re.search(r"\b(?:bye|goodbye|see you)\b", text):
        return "Goodbye."
    return "That's outside what I can help with here: I answer questions about the map and direct the robot."
