"""Rules-router intents that read the map: quality, summary, spatial relations, visual questions,
lists, descriptions and search."""

from __future__ import annotations

import re
from typing import Any

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    NoCallDecision,
    ToolCallDecision,
)
from ._lexicon import KNOWN_CLASSES, lengths, singular
from ._linking import Resolved
from ._rules_base import (
    _POV,
    _QUALITY_SUPERLATIVE_AS_LIST,
    _SUPERLATIVE_AS_LIST,
    _VISUAL,
    RuleContext,
    _clarify_target,
    _clean_np,
    _place,
    _plural_class,
    _query_text,
    _relation_holds,
    _target,
    _thresholds,
    _unknown_class_word,
)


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
