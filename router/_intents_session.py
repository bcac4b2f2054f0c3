"""Rules-router intents for memory, highlights, the viewpoint and mission status."""

from __future__ import annotations

import re
from typing import Any

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    ToolCallDecision,
)
from ._rules_base import (
    _VISUAL,
    MARK_REF,
    RuleContext,
    _after,
    _clarify_target,
    _clean_np,
    _coordinates,
    _object_group,
    _place,
    _query_text,
    _split_id_runs,
    _target,
)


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
    ann = re.search(r"\b(?:annotate|tag|label)\b (.+?) (?:with|as|saying) (.+)$", t) or _WRITE_NOTE.search(t)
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


_PLAIN = {"the", "a", "an", "my", "our", "that", "this", "those", "these", "one", "old", "new"}


def _described(ctx: RuleContext, phrase: str) -> bool:
    """The phrase says more than its class word: a word no predicate of the resolver used."""
    hit = ctx.linker.index.match(phrase)
    if hit is None:
        return False
    toks = phrase.split()
    extra = [w for w in toks[: hit[2]] + toks[hit[3] :] if w not in _PLAIN]
    parsed = ctx.linker.referring.parse(phrase)
    used = bool(parsed.colors or parsed.size or parsed.ordinal or parsed.superlative or parsed.relations)
    return bool(extra) and not used


# writing a note: "put a note on the sofa saying it is dirty", "leave a comment on the tv that it flickers"
_WRITE_NOTE = re.compile(
    r"\b(?:put|leave|add|attach|stick|pin|place|make|write|drop) (?:a |an )?(?:note|comment|annotation|memo|remark) "
    r"(?:on|to|for|about|at|by) (.+?)(?:,? (?:saying|that says|that reads|reading|with the text|that)|\s*:) (.+)$"
)


def _recall(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if _WRITE_NOTE.search(t):
        return None  # a note to write, not to read back (before: "put a note on the sofa ..." was a recall)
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
        if res.ambiguous and res.ids and not _described(ctx, _clean_np(rest)):
            return _clarify_target(ctx, res, "recall the notes of")
        # "what did I say about the broken chair": the words the map cannot resolve ("broken") are what
        # the notes say, so the memories are searched before asking which chair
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


def _highlight(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not re.search(r"\b(?:highlight\w*|light up|outline|point out|flag)\b", t) and MARK_REF.search(t):
        return None  # "drive to my mark": "mark" names the operator's floor mark, not the verb
    if re.match(r"^point (?:at|to) (?!me\b|you\b|it\b|this\b|that\b)", t):
        t = "point out " + t.split(" ", 2)[2]  # "point at the second table": show it, as "point out" does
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
    if re.search(
        r"\b(?:go|head|move|navigate|walk|come|get)\b.*\b(?:to|towards?|over to)\b.*\b(?:and|then)\s*$",
        t[: m.start()],
    ):
        return None  # "go to the tv and look at it": a goal (the robot faces what it goes to)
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
    if not res.ids and rest:  # "take me to the charging corner": a named place before asking
        place = _place(ctx, rest)
        pt = ctx.linker.places.get(place.lower()) if place is not None else None
        if pt is not None:
            return ToolCallDecision(name="set_viewpoint", arguments={"point": list(pt)})
    return _clarify_target(ctx, res, "look at")


def _show(ctx: RuleContext) -> Decision | None:
    """ "show me the lamp" (one object): move the view to it; "show me all chairs" stays a listing."""
    m = re.match(
        r"^(?:show|point out|indicate) (?:me |us )?(?:the |this |that |where the )?(.+?)(?: is)?$", ctx.text
    )
    if m is None or re.search(r"\b(?:all|every|each|how many|list|objects|things|items)\b", ctx.text):
        return None
    if re.search(
        r"\b(?:next to|near|beside|by|on|on top of|under|underneath|below|around|close to)\b"
        r"(?! (?:the |my |your )?(?:far )?(?:left|right)\b(?! of))",
        m.group(1),
    ):
        return None  # "show the lamp next to the sofa": a spatial listing, not one referent
    res = ctx.linker.resolve(_clean_np(m.group(1)))
    if res.single is not None:
        return ToolCallDecision(name="set_viewpoint", arguments={"object_id": res.single})
    return None
