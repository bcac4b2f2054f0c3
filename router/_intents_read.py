"""Rules-router intents that read the map: quality, summary, spatial relations, visual questions,
lists, descriptions and search.

Each pattern is compiled once below, named for what it recognises, and grouped by the intent that
uses it; the functions read as the order in which an utterance is tried against them.
"""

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

# -- quality ------------------------------------------------------------------------------------
_QUALITY_OF_ONE = re.compile(
    r"\b(?:psnr|quality|coverage|reconstruction)\b (?:of|for|on) (.+)$|"
    r"\bhow (?:well|good|badly) (?:is|are|was|has) (.+?) (?:been )?(?:reconstructed|mapped|scanned|covered|captured|rendered)\b|"
    r"^(?:is|was) (.+?) (?:well|badly|poorly|properly) (?:reconstructed|mapped|scanned|covered|captured)\b"
)
_COLLECTIVE_NOUN = re.compile(r"\b(?:objects|things|items|scene|map|room|everything|all)\b")
_SORT_BY_QUALITY = re.compile(
    r"\b(?:sort(?:ed)?|order(?:ed)?|rank(?:ed)?) by (?:quality|psnr|coverage)\b|\bby (?:quality|psnr)\b"
)
_QUALITY_SUPERLATIVE = re.compile(
    r"\b(?:(?:the )?(lowest|worst|poorest|weakest|least|smallest|highest|best|most|biggest|largest) "
    r"(psnr|quality|coverage|rendering|reconstruction|reconstructed|covered|scanned|mapped|blurry|detailed))\b"
)
_NUMBER = re.compile(r"\b(\d+)\b")
_QUALITY_UNIT = re.compile(r"\b(?:coverage|covered|psnr|db|decibels?)\b")
_FILTER_CLAUSE = re.compile(r"\b(?:with|whose|that have|having|where|below|under|above|over)\b")
_REPORT = re.compile(r"\breport\b")
_LIST_VERB = re.compile(r"^(?:list|enumerate|sort)\b")
_HOW_GOOD_IS_THE_MAP = re.compile(
    r"\bhow (?:good|well|bad|accurate|complete)\b.*\b(?:reconstruct\w*|map|mapped|scan\w*|quality|rendering)\b|"
    r"\b(?:need|needs|require|requires|want|could use)\b.*\b(?:scanning|rescanning|rescan|more views|revisit\w*|another scan)\b"
)
_QUALITY_TOPIC = re.compile(
    r"\b(?:quality|psnr|poorly|badly|blurry|blurred|fuzzy|low detail|incomplete|under ?scanned|"
    r"not (?:well )?(?:scanned|mapped|reconstructed|captured|covered)|(?:poor|low|bad|weak) (?:coverage|reconstruction|scan|detail)|"
    r"need(?:s)? (?:a )?(?:rescan|reinspect|more views|another look|better scan)|worst reconstructed|reconstructed worst)\b"
)
_DECIBELS = re.compile(r"(\d+(?:\.\d+)?) ?(?:db|decibels?)\b")
_PERCENT = re.compile(r"(\d+(?:\.\d+)?) ?(?:%|percent)")
_LIST_REQUEST = re.compile(r"^(?:list|show|give|find|get|which objects have|objects with)\b")
_COMPARISON = re.compile(r"\b(?:below|under|less than|lower than|above|over|more than|at least|at most)\b")
_ABOVE = re.compile(r"\b(?:above|over|more than|at least|higher than|greater than)\b")
_WORST_N = re.compile(
    r"\b(?:top|worst|first|bottom|lowest) (\d+)\b|\b(\d+) (?:worst|lowest|most blurry|poorest|objects|things|items)\b"
)
_LOW_WORDS = {"lowest", "worst", "poorest", "weakest", "least", "smallest"}
_COVERAGE_WORDS = {"coverage", "covered", "scanned", "mapped"}

# -- summary ------------------------------------------------------------------------------------
_SUMMARY = re.compile(
    r"\b(?:summary|summari[sz]e|overview|recap|rundown)\b|\bwhat (?:have|did) you (?:mapped|map|seen|see|found|scanned|discovered)\b|"
    r"\bwhat (?:is|do you see|can you see|have you (?:mapped|seen|found)|is there|objects are there)\b(?: (?:all|everything))? ?(?:in|around) (?:the |this )?(?:scene|room|map|area|space|environment|house|office|place)\b|"
    r"\bdescribe (?:the |this )?(?:scene|room|map|area|space|environment|surroundings)\b|"
    r"\b(?:state|status) of the (?:map|scene)\b|\bhow (?:big|large) is the (?:map|scene|room)\b|"
    r"\bhow many objects (?:are there )?(?:in total|altogether|overall|in the (?:map|scene|room))\b|\bwhat is in here\b|\bwhat is around (?:me|us)\b|"
    r"\bwhat (?:do we|do you|have we) (?:have|got) (?:here|in (?:the|this) (?:room|map|scene))\b"
)

# -- spatial ------------------------------------------------------------------------------------
_SORT_BY_DISTANCE = re.compile(r"\b(?:by|in order of|ordered by|sorted by|sort by) distance\b")
_DISTANCE_BETWEEN = re.compile(
    r"\b(?:how far|distance|how many (?:meters|metres|m))\b.*?\b(?:between|from|is|to)\b\s*(.+?)\s*\b(?:and|from|to)\b\s*(.+)$"
)
_HOW_FAR_APART = re.compile(r"\bhow far apart (?:are|is)\s*(.+?)\s*\band\b\s*(.+)$")
_BETWEEN = re.compile(r"\bbetween\b\s*(.+?)\s*\band\b\s*(.+)$")
_ASKS_FOR_OBJECTS = re.compile(r"\b(?:what|which|anything|objects?|things?|is there|list|show|find)\b")
_EXTREMUM = re.compile(r"\b(nearest|closest|farthest|furthest)\b(?: (?:to|from))?\s*(.*)$")
_ACTION_VERB = re.compile(
    r"^(?:go|drive|move|navigate|head|inspect|approach|patrol|highlight|look|remember|forget|describe)\b"
)
_QUESTION_OPENER = re.compile(r"^(?:what|which|where|find|show|tell|give|is|name|the|a)\b")
_STARTS_WITH_EXTREMUM = re.compile(r"^(?:nearest|closest|farthest|furthest)")
_LEADING_LINK_WORD = re.compile(r"^(?:to|from|is|of)\s+")
_GENERIC_NOUN = re.compile(r"\b(?:object|thing|item)s?\b")
_LEADING_GENERIC_NOUN = re.compile(r"^(?:(?:object|thing|item|one)s?\b\s*)?(?:(?:to|from|is|of)\s+)?")
_SPEAKER_OR_ROBOT = re.compile(r"(?:me|us|the robot|robot|you|here|my position|where i am|the operator)")
_OPERATOR_WORD = re.compile(r"\b(?:me|us|my|here|where i am|operator)\b")
_EXTREMUM_COUNT = re.compile(
    r"\b(\d+) (?:\w+ )?(?:nearest|closest|farthest|furthest)\b|\b(?:nearest|closest|farthest|furthest) (\d+)\b"
)
_RELATION_CUES: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("on", re.compile(r"\b(?:on top of|on|sitting on|lying on|placed on|resting on)\b")),
    ("under", re.compile(r"\b(?:under|underneath|beneath|below)\b")),
    ("left_of", re.compile(r"\b(?:to the left of|left of|on the left of|left side of)\b")),
    ("right_of", re.compile(r"\b(?:to the right of|right of|on the right of|right side of)\b")),
    (
        "near",
        re.compile(
            r"\b(?:near|next to|close to|around|beside|by|nearby|in the vicinity of|within \d+(?:\.\d+)? \w+ of|adjacent to)\b"
        ),
    ),
)
_WHAT_IS_X_NEXT_TO = re.compile(
    r"^(?:what|which \w+) (?:is|are) (.+?) (next to|near|beside|close to|by|sitting on|standing on|on top of|on|under|underneath|below)$"
)
_IS_X_RELATED_TO_Y = re.compile(
    r"^(?:is|are) (?:there )?(?:the |a |an |any |some )?(.+?) (on top of|on|under|underneath|below|beneath|near|next to|"
    r"close to|beside|by|left of|to the left of|right of|to the right of) (.+)$"
)
_RELATION_QUESTION = re.compile(
    r"^(?:what|which|is there|are there|anything|list|show|find|tell|give|objects?|things?|how many|name|any)\b"
)
_SORT_CLAUSE = re.compile(
    r"\b(?:sorted|ordered|ranked|sort|order|rank)? ?by (?:quality|psnr|distance|name|label|coverage|size|id)\b.*$"
)
_FIRST_PERSON = re.compile(r"\b(?:my|me|i)\b")
_NEAR_WORDS = {"next to", "near", "beside", "close to", "by"}
_ON_WORDS = {"on", "on top of", "sitting on", "standing on"}

# -- visual questions ---------------------------------------------------------------------------
_VISUAL_OPENER = re.compile(
    r"^(?:what|which|is|are|does|do|can|could|how|tell|describe|any|has|have|read|look|see|check|spot|notice)\b"
)
_DEICTIC = re.compile(r"\b(?:this|that|it)\b")

# -- lists --------------------------------------------------------------------------------------
_WHICH_CLASS_EXISTS = re.compile(
    r"^(?:what|which|any) ([a-z ]+?) (?:are there|do (?:we|you|i) (?:have|see)|are (?:in|on|around|here|visible|mapped)|"
    r"exist|can you see|have you (?:found|seen|mapped)|did you (?:find|see|map)|are in the (?:room|map|scene))\b"
)
_BARE_CLASS = re.compile(
    r"(?:give me |get me |show me |show |list )?(?:the |all |all the |every |each )?([a-z ]+?)"
)
_INVENTORY = re.compile(r"(?:the |an |full |complete )?(?:inventory|object list|list of objects)")
_LIST_TOPIC = re.compile(
    r"\b(?:list|enumerate|how many|count|number of|show (?:me )?(?:all|every|the)|which (?:objects|things|items)|what (?:objects|things|items)|"
    r"all (?:the )?\w+s\b|are there any|is there any|give me (?:all|every|a list)|sort|sorted|ordered|every)\b"
)
_EXTREMUM_CLAUSE = re.compile(r"\b(?:closest|nearest|farthest|furthest)\b.*$")
_FROM_SPEAKER_OR_ROBOT = re.compile(r"\b(?:to|from) (?:me|us|the robot|robot|you)\b")
_COUNT_WORD = re.compile(r"\b(?:how many|list|are there any|is there any|count)\b")
_AFTER_COUNT_WORD = re.compile(r"\b(?:how many|list|are there any|is there any|count)\b(.*)$")
_BY_DISTANCE = re.compile(r"\b(?:closest|nearest|distance|by distance|nearest first|closest first)\b")
_SPEAKER = re.compile(r"\b(?:me|my|i am)\b")
_BY_QUALITY = re.compile(r"\b(?:by|sorted by|ordered by|order of|sort by) (?:quality|psnr)\b")
_BY_COVERAGE = re.compile(r"\b(?:by|sorted by|ordered by|order of|sort by) coverage\b")
_BY_LABEL = re.compile(
    r"\b(?:by|sorted by|ordered by|alphabetical(?:ly)?|sort by) (?:label|name)\b|\balphabetical"
)
_LIST_LIMIT = re.compile(
    r"\b(?:first|top|closest|nearest|only|up to|at most|limit(?: to)?) (\d+)\b|\b(\d+) (?:closest|nearest|objects|things|items)\b"
)
_IN_PLACE = re.compile(r"\bin (?:the )?([a-z]+(?: [a-z]+)?)$")

# -- describe -----------------------------------------------------------------------------------
_DESCRIBE = re.compile(
    r"\b(?:describe|tell me (?:more |everything |all |something |anything )?about|details (?:of|on|about|for)|info(?:rmation)? (?:on|about|for)|"
    r"what (?:is|are) (?:this|that|it|these|those)\b|what do you know about|give me (?:the )?details|"
    r"more about|what is (?:object|item|id|number) \d+|what is #\d+|properties of|stats (?:of|for|on)|"
    r"what is (?:the )?(?:object|thing|item|one)(?: that)? (?=i am (?:pointing|looking|aiming) at)|"
    # "what am i pointing at": the pointed object (deixis)
    r"what (?:am i|are we) (?:pointing|aiming) at$)"
)
_ENDS_DEICTIC = re.compile(r"\b(?:this|that|it|these|those)$")
_WHAT_IS_ID = ("what is object", "what is item", "what is id", "what is number", "what is #")

# -- find ---------------------------------------------------------------------------------------
_FIND = re.compile(
    r"\b(?:find|where is|where are|where can i find|where did|locate|search(?: for)?|look for|look up|is there an?|are there|"
    r"do we have|do you see an?|have you seen|spot|seek|any sign of|show me where|where|which one is|got an?)\b"
)
_FIND_FILLER = re.compile(r"\b(?:in the (?:map|scene|room)|around here|anywhere|for me|located|placed|go)\b")
_LEADING_ME = re.compile(r"^(?:me |us )")
# "where did you see the vase", "where have you seen a ball": who saw it is no part of the query
_WHO_SAW = re.compile(
    r"^(?:(?:did|have|had|do|can) )?(?:you|we|i) (?:last |first |ever )?(?:see|seen|saw|spot|spotted|find|found|notice|noticed|"
    r"put|leave|left|map|mapped)\b\s*"
)
_PLURAL_CUE = re.compile(r"\b(?:all|every|each)\b|\bwhere are\b|\bare there\b")
_PRONOUNS = {"it", "this", "that", "they", "them"}


def _quality(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    one = _QUALITY_OF_ONE.search(t)
    if one:
        phrase = next(g for g in one.groups() if g)
        if not _COLLECTIVE_NOUN.search(phrase):
            res = ctx.linker.resolve(_clean_np(phrase))
            if res.single is not None:
                return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
            if res.ids or res.label:
                return _clarify_target(ctx, res, "report on")
    if _SORT_BY_QUALITY.search(t):
        return None
    # "the object with the lowest coverage": list_objects sorted, limit 1
    sup = _QUALITY_SUPERLATIVE.search(t)
    if sup:
        low = sup.group(1) in _LOW_WORDS or sup.group(2) == "blurry"
        key = "coverage" if sup.group(2) in _COVERAGE_WORDS else "quality"
        if low:
            n = _NUMBER.search(t)
            la0: dict[str, Any] = {"sort_by": key, "limit": int(n.group(1)) if n else 1}
            h0 = ctx.linker.index.match(t[: sup.start()] + " " + t[sup.end() :])
            if h0 is not None:
                la0 = {"label": ctx.linker.label_of(h0[0]), **la0}
            return ToolCallDecision(name="list_objects", arguments=la0)
    thresholds = _thresholds(t)
    if thresholds and _QUALITY_UNIT.search(t):
        head = _FILTER_CLAUSE.split(t)[0]
        hl = ctx.linker.index.match(head)
        only_max = not any(k.startswith("min") for k in thresholds)
        if only_max and hl is None and (_REPORT.search(t) or not _LIST_VERB.match(t)):
            # "which objects are below 20 db": the quality report with that threshold
            qa = {("max_psnr_db" if k == "max_quality_db" else k): v for k, v in thresholds.items()}
            return ToolCallDecision(name="quality_report", arguments=qa)
        la: dict[str, Any] = {}
        if hl is not None:
            la["label"] = ctx.linker.label_of(hl[0])
        la.update(thresholds)
        return ToolCallDecision(name="list_objects", arguments=la)
    if _HOW_GOOD_IS_THE_MAP.search(t):
        return ToolCallDecision(name="quality_report", arguments={})
    if not _QUALITY_TOPIC.search(t):
        return None
    args: dict[str, Any] = {}
    db = _DECIBELS.search(t)
    cov = _PERCENT.search(t)
    explicit_list = _LIST_REQUEST.search(t) and _COMPARISON.search(t)
    if explicit_list and (db or cov) and not _REPORT.search(t):
        la = {}
        above = _ABOVE.search(t)
        if db:
            la["min_quality_db" if above else "max_quality_db"] = float(db.group(1))
        if cov:
            la["min_coverage" if above else "max_coverage"] = float(cov.group(1)) / 100.0
        return ToolCallDecision(name="list_objects", arguments=la)
    if db:
        args["max_psnr_db"] = float(db.group(1))
    if cov:
        args["max_coverage"] = float(cov.group(1)) / 100.0
    lim = _WORST_N.search(t)
    if lim:
        args["limit"] = int(lim.group(1) or lim.group(2))
    return ToolCallDecision(name="quality_report", arguments=args)


def _summary(ctx: RuleContext) -> Decision | None:
    if _SUMMARY.search(ctx.text):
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
    m = None if _SORT_BY_DISTANCE.search(t) else _DISTANCE_BETWEEN.search(t) or _HOW_FAR_APART.search(t)
    if m:
        a, b = lk.resolve(_clean_np(m.group(1))), lk.resolve(_clean_np(m.group(2)))
        if a.single is not None and b.single is not None:
            return ToolCallDecision(
                name="spatial_query",
                arguments={"relation": "distance", "target_id": a.single, "second_id": b.single},
            )
        bad = a if a.single is None else b
        return _clarify_target(ctx, bad, "measure from")
    m = _BETWEEN.search(t)
    if m and _ASKS_FOR_OBJECTS.search(t[: m.start()]):
        a, b = lk.resolve(_clean_np(m.group(1))), lk.resolve(_clean_np(m.group(2)))
        if a.single is not None and b.single is not None:
            args: dict[str, Any] = {"relation": "between", "target_id": a.single, "second_id": b.single}
            return ToolCallDecision(name="spatial_query", arguments=args)
        return _clarify_target(ctx, a if a.single is None else b, "")
    # "which chair is nearest the door", "what is the closest object to the robot"
    m = _EXTREMUM.search(t)
    np_first = ctx.linker.index.match(" ".join(t.split()[:3])) is not None and not _ACTION_VERB.match(t)
    if m and (_QUESTION_OPENER.match(t) or np_first or _STARTS_WITH_EXTREMUM.match(t)):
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
                after = _LEADING_LINK_WORD.sub("", after)
                label_hit, tail = th, after
        args = {"relation": relation}
        if label_hit is not None and not _GENERIC_NOUN.search(" ".join(head.split()[-2:])):
            args["label"] = lk.label_of(label_hit[0])
        tail = _LEADING_GENERIC_NOUN.sub("", tail or "").strip()
        if tail and not _SPEAKER_OR_ROBOT.fullmatch(tail):
            ref = lk.resolve(_clean_np(tail))
            if ref.single is not None:
                args["target_id"] = ref.single
            elif ref.ids or ref.unknown_word or ref.label:
                return _clarify_target(ctx, ref, "")
        else:
            who = "operator" if _OPERATOR_WORD.search(tail) else "robot"
            if relation == "nearest":
                # "which chair is closest to me": list_objects sorted by distance, limit 1 (or N)
                count = _EXTREMUM_COUNT.search(t)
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
    inverse = _WHAT_IS_X_NEXT_TO.match(t)
    if inverse:  # "what is the lamp next to": the lamp is the subject; ask what is near it
        subj = lk.resolve(_clean_np(inverse.group(1)))
        if subj.single is not None:
            word = inverse.group(2)
            rel_ = "near" if word in _NEAR_WORDS else "under" if word in _ON_WORDS else "on"
            return ToolCallDecision(
                name="spatial_query", arguments={"relation": rel_, "target_id": subj.single}
            )
    yes_no = _IS_X_RELATED_TO_Y.match(t)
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
                args_yn["label"] = lk.label_of(hit_yn[0])
            if pov_operator and rel_ in {"left_of", "right_of"}:
                args_yn["viewpoint"] = "operator"
            return ToolCallDecision(name="spatial_query", arguments=args_yn)
    if not _RELATION_QUESTION.match(t) and not np_first:
        return None
    t = _SORT_CLAUSE.sub("", t).strip()
    for relation, cue in _RELATION_CUES:
        m = cue.search(t)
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
            args["label"] = lk.label_of(hh[0])
        if relation == "near":
            for val, _s, _e in lengths(t):
                args["radius_m"] = round(val, 4)
                break
        if relation in {"left_of", "right_of"} and (pov_operator or _FIRST_PERSON.search(t)):
            args["viewpoint"] = "operator"
        return ToolCallDecision(name="spatial_query", arguments=args)
    return None


def _visual(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    if not _VISUAL.search(t) or not _VISUAL_OPENER.match(t):
        return None
    if re.match(r"^how many\b", t):
        return None  # "how many chairs do you see": a count, not a question about one object's looks
    args: dict[str, Any] = {"question": ctx.raw.strip()}
    res = None
    if _DEICTIC.search(t):
        d = ctx.linker.deixis()
        if d.single is not None:
            res = d
    if res is None:
        cand = ctx.linker.resolve(_clean_np(t))
        if cand.single is not None:
            res = cand
        elif cand.ambiguous and cand.ids:
            return _clarify_target(ctx, cand, "ask about")
    if res is not None and res.single is not None:
        args["object_id"] = res.single
    return ToolCallDecision(name="answer_visual_question", arguments=args)


def _list(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    wh = _WHICH_CLASS_EXISTS.match(t)
    if wh:
        lab = _plural_class(ctx, wh.group(1))
        if lab is not None:
            return ToolCallDecision(name="list_objects", arguments={"label": lab})
    bare = _BARE_CLASS.fullmatch(t)
    if bare and len(bare.group(1).split()) <= 3:
        lab = _plural_class(ctx, bare.group(1))
        if lab is not None and ctx.linker.index.match(bare.group(1)) is not None:
            return ToolCallDecision(name="list_objects", arguments={"label": lab})
    if _INVENTORY.fullmatch(t):
        return ToolCallDecision(name="list_objects", arguments={})
    if not _LIST_TOPIC.search(t):
        return None
    args: dict[str, Any] = {}
    scope = _EXTREMUM_CLAUSE.sub("", t)
    scope = _FROM_SPEAKER_OR_ROBOT.sub("", scope)
    hit = ctx.linker.index.match(scope or t)
    if hit is not None:
        args["label"] = ctx.linker.label_of(hit[0])
    elif _COUNT_WORD.search(t):
        m = _AFTER_COUNT_WORD.search(t)
        label = _unknown_class_word(m.group(1) if m else "")
        if label and singular(label.split()[-1]) not in KNOWN_CLASSES and label not in KNOWN_CLASSES:
            return NoCallDecision(reply="I can only count and list objects in the map.")
        if label:
            args["label"] = label
    if _BY_DISTANCE.search(t):
        args["sort_by"] = "distance"
        args["reference"] = "operator" if _SPEAKER.search(t) else "robot"
    elif _BY_QUALITY.search(t):
        args["sort_by"] = "quality"
    elif _BY_COVERAGE.search(t):
        args["sort_by"] = "coverage"
    elif _BY_LABEL.search(t):
        args["sort_by"] = "label"
    lim = _LIST_LIMIT.search(t)
    if lim:
        args["limit"] = int(lim.group(1) or lim.group(2))
    m = _IN_PLACE.search(t)
    if m:
        place = _place(ctx, m.group(1))
        if place is not None:
            args["region"] = place
    return ToolCallDecision(name="list_objects", arguments=args)


def _describe(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = _DESCRIBE.search(t)
    if m is None:
        return None
    rest = t[m.end() :].strip(" ,")
    if m.group(0).startswith("what") and _ENDS_DEICTIC.search(m.group(0)):
        rest = m.group(0).split()[-1] + (" " + rest if rest else "")
    if m.group(0).startswith(_WHAT_IS_ID):
        rest = m.group(0)[len("what is ") :]
    res = _target(ctx, rest or None)
    if res.single is not None:
        return ToolCallDecision(name="describe_object", arguments={"object_id": res.single})
    return _clarify_target(ctx, res, "describe")


def _find(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = _FIND.search(t)
    if m is None:
        return None
    rest = t[m.end() :].strip(" ,")
    rest = _FIND_FILLER.sub(" ", rest)
    rest = _LEADING_ME.sub("", rest).strip()
    rest = _WHO_SAW.sub("", rest).strip()
    q = _query_text(rest)
    if not q or q in _PRONOUNS:
        d = ctx.linker.deixis()
        if d.single is not None:
            return ToolCallDecision(name="describe_object", arguments={"object_id": d.single})
        return ClarifyDecision(question="What should I look for?", reason=ClarifyReason.MISSING_ARGUMENT)
    hit = ctx.linker.index.match(rest)
    plural = bool(_PLURAL_CUE.search(t)) or (
        hit is not None and any(w != singular(w) for w in rest.split()[hit[2] : hit[3]])
    )
    if hit is not None and plural and len(_clean_np(rest).split()) <= 4:
        return ToolCallDecision(name="list_objects", arguments={"label": ctx.linker.label_of(hit[0])})
    return ToolCallDecision(name="find_objects", arguments={"query": q[:200]})
