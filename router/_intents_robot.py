"""Rules-router intents that direct the robot: missions and navigation (always proposals)."""

from __future__ import annotations

import math
import re
from typing import Any

from scene_model import Vec3

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
)
from ._lexicon import lengths
from ._rules_base import (
    MARK_REF,
    RuleContext,
    _clarify_target,
    _clean_np,
    _coordinates,
    _place,
    _plural_class,
    _quality_targets,
    _split_id_runs,
    _standoff,
)

_MISSION_CUES: tuple[tuple[str, str], ...] = (
    (
        "reinspect",
        r"\b(?:reinspect|rescan|rescanning|reobserve|remap|revisit|re ?capture|scan (?:\w+ )*again|look again at|"
        r"inspect (?:\w+ )*again|get (?:more|better|new) (?:views|images|data|coverage|scans?)|improve (?:the )?(?:reconstruction|quality|scan|map|coverage)|"
        r"(?:refresh|update) (?:the )?(?:scan|reconstruction|views?)|"
        r"redo (?:the |its |that |this )?(?:scan|inspection|capture|reconstruction|views?)(?: of)?|redo (?:it|that|this))\b",
    ),
    (
        "patrol",
        r"\b(?:patrol|make (?:the |a )?rounds?|do (?:a |the )?rounds?|tour|circuit|sweep|"
        r"visit (?=.*(?:,|\band\b|\bthen\b)|(?:each|every|all)\b)|"
        r"(?:do|make|run) (?:a )?(?:lap|loop) (?:of|through|past|via|between))\b",
    ),
    (
        "inspect",
        r"\b(?:inspect|examine|check out|take a (?:closer )?look at|have a (?:closer )?look at|scan|survey|investigate|check on|"
        r"(?:run|do|perform|start|carry out) an? (?:inspection|examination|survey) (?:of|on)|inspection of|"
        # going round one object is an orbit (the inspect mission's viewpoints); round the room is a patrol
        r"orbit|circle(?! back)|(?:go|walk|drive|move|roll|do (?:a |one )?(?:lap|loop|circle)) (?:all )?(?:a)?round"
        r"(?! (?:the |this |our )?(?:room|area|house|office|place|space|map|floor|apartment|flat|building)\b)|"
        r"look (?:more )?closely at|take a close look at|have a close look at|get a close look at)\b",
    ),
    ("approach", r"\b(?:approach|get close to|get closer to|move closer to|go closer to|move up to)\b"),
)


# A repetition of an observation is a reinspect wherever its target sits: "take another look at the vase",
# "give the bookshelf another scan", "swing by the lamp again", "go back and look at the plant", "get a few
# more views of the laptop". ``tgt`` (when the frame has one) is the target inside the frame.
_AGAIN = r"(?:again|once more|one more time|a second time)"
_ANOTHER = r"(?:another|a second|a fresh|one more|a new)"
_LOOK_NOUN = r"(?:look|peek|glance|scan|pass|view|sweep|inspection|check|once over|go|shot)"
_REVISIT_VERB = (
    r"(?:revisit|visit|swing by|swing past|drop by|pop by|pass by|go by|go past|go back to|head back to|"
    r"return to|come back to|circle back to|check|check on|inspect|examine|survey|photograph|film|capture|image|map|scan)"
)
_REOBSERVE_FRAMES: tuple[re.Pattern[str], ...] = (
    re.compile(rf"\bgive (?P<tgt>.+?) (?:{_ANOTHER} {_LOOK_NOUN}|a (?:rescan|reinspection|second look))\b"),
    re.compile(
        rf"\b(?:take|have|get|grab|do|make|give it) {_ANOTHER} {_LOOK_NOUN}(?: (?:at|of|on|over|around))?\b"
    ),
    re.compile(
        # (the request prefix "i need" / "i want" is stripped before the rules: the frame may open the sentence)
        r"(?:^|\b(?:get|grab|take|capture|collect|shoot|record|gather|acquire|need|want|would like) )"
        r"(?:a (?:few|couple(?: of)?) |some |several )?"
        r"(?:more|extra|additional|new|better|fresh|closer) (?:views|images|pictures|photos|shots|scans|angles|frames|"
        r"data|coverage|observations)(?: (?:of|on|for|from|around))?\b"
    ),
    re.compile(
        r"\b(?:go|head|come|drive|run) back (?:and |to )?(?:look at|view|see|check|check on|scan|inspect|film|photograph)"
        rf" (?P<tgt>.+?)(?: {_AGAIN})?$"
    ),
    re.compile(
        r"\b(?:go|head|come|drive|run)(?: and| to)? (?:look at|view|see|check|check on|scan|inspect|film|photograph)"
        rf" (?P<tgt>.+?) {_AGAIN}\b"
    ),
    re.compile(
        rf"\b{_REVISIT_VERB} (?P<tgt>.+?)(?: (?:and|then) (?:look at|view|see|check|check on|scan|inspect|film|"
        rf"photograph) (?:it|them|this|that))? {_AGAIN}\b"
    ),
)
# why the operator asks, after the target: "reinspect the sofa, it looks blurry", "... since it is incomplete"
_REASON_VERB = r"(?: is| are| was| were| looks?| seems?| appears?| got| has| have| came out| turned out)\b.*"
# (without a comma, "that" opens a relative clause that says which objects: "rescan everything that looks bad")
_REASON = re.compile(
    r"\s*(?:,\s*|\s)(?:(?:because|since|cause|coz) .*|as (?:it|this|that|they)\b.*|(?:it|this|they|he|she)"
    + _REASON_VERB
    + r")$|\s*,\s*that"
    + _REASON_VERB
    + "$"
)
_QUALITY_WORDS = re.compile(
    r"\b(?:poorly|badly|low quality|blurry|bad|worst|incomplete|under ?scanned|not well|poor|low coverage|weak)\b"
)


def _reobserve_frame(t: str) -> tuple[int, int, str | None] | None:
    """The leftmost repetition-of-observation frame: (start, end, its inner target or None)."""
    found: list[tuple[int, int, str | None]] = []
    for pat in _REOBSERVE_FRAMES:
        m = pat.search(t)
        if m is not None:
            tgt = m.groupdict().get("tgt")
            found.append((m.start(), m.end(), tgt.strip(" ,") if tgt else None))
    return min(found, key=lambda f: f[0]) if found else None


# a question about what happened: "did you go to the sofa", "have you inspected the lamp" ("have the robot
# go to the sofa" is a request)
_PAST_QUESTION = re.compile(
    r"^(?:did|has|had|was|were)\b|^have (?:you|we|i|they|the robot)\b"
    r"(?! (?:go|drive|move|head|inspect|scan|rescan|reinspect|patrol|visit|approach)\b)"
)


def _mission_cue(t: str) -> tuple[str, int, int, str | None] | None:
    """The mission a sentence asks for: (name, cue start, cue end, a target inside the cue or None).

    A question ("what did the robot inspect?") asks for no mission but a patrol ("can you patrol ...").
    """
    if _PAST_QUESTION.match(t):
        return None  # "did you rescan the sofa", "did the robot patrol the cups": a question about the past
    # "do you ..." asks; "do a lap around the chair" / "do a rescan" is an imperative
    question = (
        re.match(r"^(?:what|which|how|where|is|are|does|do(?! (?:a|an|one|another|the rounds)\b))\b", t)
        is not None
    )
    frame = None if question else _reobserve_frame(t)
    for name, cue in _MISSION_CUES:
        if question and name != "patrol":
            continue
        m = re.search(cue, t)
        if name == "reinspect" and frame is not None and (m is None or frame[0] <= m.start()):
            return ("reinspect", *frame)
        if m is None:
            continue
        if (
            m.start() > 0
            and re.fullmatch(r"scan|rescan|survey|inspection|tour|sweep|circuit|patrol|orbit", m.group(0))
            and re.match(r"\s+(?:looks?|is|are|was|were|seems?|appears?|came out|turned out)\b", t[m.end() :])
        ):
            continue  # "the printer scan looks bad": a noun in a statement, no request for a mission
        inner = None
        if re.search(r"\bagain$", m.group(0)):  # "scan the door again": the target sits inside the cue
            inner = re.sub(r"^(?:scan|inspect)\s+|\s*again$", "", m.group(0)).strip() or None
        return name, m.start(), m.end(), inner
    return None


def _alternatives(ctx: RuleContext, phrase: str, what: str) -> ClarifyDecision | None:
    """ "the kettle or the printer": the operator offers a choice; which one is asked, never picked."""
    if not re.search(r"\bor\b", phrase) or re.search(r"\bor (?:so|something|rather|else)\b", phrase):
        return None
    ids: list[int] = []
    for alt in re.split(r"\s*,?\s*\bor\b\s*(?:maybe |perhaps |possibly |else )?", phrase):
        alt = re.sub(r"^(?:either|maybe|perhaps)\s+", "", alt.strip(" ,"))
        if not alt:
            continue
        res = ctx.linker.resolve(_clean_np(alt))
        ids.extend(i for i in res.ids if i not in ids)
    if len(ids) < 2:
        return None
    return ClarifyDecision(
        question=f"Which one should I {what}? You named {len(ids)}: {', '.join(str(i) for i in ids[:8])}.",
        reason=ClarifyReason.AMBIGUOUS_TARGET,
        candidates=ids[:20],
    )


def _mission(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    cue = _mission_cue(t)
    if cue is None:
        return None
    name, start, end, inner = cue
    if name == "inspect" and re.search(r"\b(?:quality|reconstruction) report\b", t):
        return None
    rest = t[end:].strip(" ,")
    stand = _standoff(t)
    if stand is not None:
        # "approach the armchair, stay half a metre away": the distance clause is no target
        rest = re.sub(
            r"\s*,?\s*\b(?:and |but |while |whilst )?(?:stay(?:ing)?|keep(?:ing)?|stop|remain(?:ing)?|hold|leaving|leave)\b.*$|"
            r"\s*,?\s*\b(?:to |at |within )?\d+(?:\.\d+)? ?(?:m|cm|mm|meters?|metres?|centimet(?:er|re)s?|feet|ft|foot)\b.*$",
            "",
            rest,
        ).strip(" ,")
    if inner is not None:
        rest = (inner + " " + rest).strip()
    rest = re.sub(r"^(?:again|the area around|around)\s+", "", rest)
    rest = _REASON.sub("", rest)
    # "walk around the armchair and take pictures": what the robot does there is the mission, not a target
    rest = re.sub(
        r"\s*\b(?:and|then|to) (?:take|get|grab|shoot) (?:some |a few )?(?:pictures|photos|images|shots|views|scans)\b.*$|"
        r"\s*\b(?:and|then) (?:scan|film|photograph|image|capture|map|inspect|look at|check|record)"
        r"(?: (?:it|them|this|that|everything))?(?: (?:again|once more|from all sides|up close))?\s*$",
        "",
        rest,
    )
    rest = re.sub(
        r"\s*\b(?:from all (?:sides|angles)|from every (?:side|angle)|up close|closely)\b", "", rest
    )
    rest = re.sub(r"\b(?:again|once more|one more time|for me|with the robot|using the robot)\b", " ", rest)
    # "visit all the chairs one by one": how, not which ("one" was read as object 1)
    rest = re.sub(
        r"\b(?:1|one) (?:by (?:1|one)|at a time|after (?:the )?(?:other|another|1|one))\b|\b(?:in turn|in sequence)\b",
        " ",
        rest,
    )
    rest = re.sub(r"\s+", " ", rest).strip(" ,")
    if name in {"reinspect", "inspect"} and _QUALITY_WORDS.search(rest) and not ctx.linker.index.match(rest):
        # "rescan the poorly reconstructed objects": the objects below the quality threshold
        bad = _quality_targets(ctx)
        if re.search(r"\b(?:worst|most blurry|lowest)\b", rest):
            bad = bad[:1]
        if not bad:
            return ClarifyDecision(
                question="No object is below the quality threshold. Which object?",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
        return MissionDecision(name=name, arguments={"target_ids": bad})  # type: ignore[arg-type]
    if name == "patrol":
        rest = re.sub(
            r"^(?:(?:the |this |our |my )?(?:(?:living |dining |meeting |class)?room|kitchen|bedroom|hall(?:way)?|"
            r"lab|area|map|scene|place|house|office|apartment|flat|floor|building|space|warehouse|workshop|"
            r"factory|depot|garage|store|shop|site|facility|plant floor|aisles?)\b\s*)",
            "",
            rest,
        )
        rest = re.sub(r"^(?:between|along|around|over|past|through|visiting|via|covering|among)\s+", "", rest)
    parts = _split_id_runs(
        [p for p in re.split(r",|\band then\b|\band\b|\bthen\b|\bas (?=the |that |this )", rest) if p.strip()]
    )
    earlier_np = _clean_np(
        _REASON.sub("", re.split(r"\b(?:looks?|seems?|appears?|is|are|was|were|came out)\b", t[:start])[0])
    )
    if (
        parts
        and re.fullmatch(r"\s*(?:it|this|that|this one|that one|them)\s*", parts[0])
        and not ctx.linker.deixis().ids
    ):
        earlier = ctx.linker.resolve(earlier_np, want_single=parts[0].strip() != "them")
        if earlier.single is not None:  # "the sofa looks blurry, can you rescan it?"
            return MissionDecision(name=name, arguments={"target_ids": [earlier.single]})  # type: ignore[arg-type]
        if earlier.ids and not earlier.ambiguous:  # "the cups look blurry, rescan them"
            return MissionDecision(name=name, arguments={"target_ids": list(earlier.ids)})  # type: ignore[arg-type]
        if earlier.ambiguous:  # "the lamp looks blurry, rescan it" with three lamps: which one
            return _clarify_target(ctx, earlier, name)
    if not parts:
        d = ctx.linker.deixis()
        if d.ids:
            return MissionDecision(name=name, arguments={"target_ids": list(d.ids)})  # type: ignore[arg-type]
        before = re.sub(
            rf"^(?:{_REVISIT_VERB}|go to|head to|drive to)\s+|\s+(?:{_AGAIN}\s*)?(?:and|then)?$",
            "",
            earlier_np,
        )
        if before and ctx.linker.index.match(before) is not None:
            # "swing by the lamp and get better views": the target before the cue
            res = ctx.linker.resolve(before, want_single=name != "patrol")
            if res.ids and not (res.ambiguous and name != "patrol"):
                return MissionDecision(name=name, arguments={"target_ids": list(res.ids)})  # type: ignore[arg-type]
            return _clarify_target(ctx, res, name)
        return ClarifyDecision(
            question=f"Which object{'s' if name == 'patrol' else ''} should the robot {name}?",
            reason=ClarifyReason.MISSING_ARGUMENT,
        )
    ids: list[int] = []
    for part in parts:
        alt = _alternatives(ctx, part, name)
        if alt is not None:
            return alt
        # "rescan the chairs": a plural class is all of them (before: which chair)
        every = (
            bool(re.search(r"\b(?:all|every|each|both)\b", part))
            or _plural_class(ctx, _clean_np(part)) is not None
        )
        res = ctx.linker.resolve(_clean_np(part), want_single=name != "patrol" and not every)
        if not res.ids or (res.ambiguous and name != "patrol" and not every):
            return _clarify_target(ctx, res, name)
        ids.extend(i for i in res.ids if i not in ids)
    if name == "approach" and stand is not None and len(ids) == 1:
        # "approach the vase but keep 1 m distance": the mission has no standoff, a goal does
        return ToolCallDecision(name="navigate_to", arguments={"object_id": ids[0], "standoff_m": stand})
    return MissionDecision(name=name, arguments={"target_ids": ids})  # type: ignore[arg-type]


_GO = (
    r"\b(?:go|goes|move|drive|walk|head|navigate|travel|run|roll|proceed|continue|carry on|come|get|return|bring (?:the robot|robot|yourself|it)|send (?:(?:the |a |our |my )?robot|it|him|her|yourself)|"
    r"take (?:the robot|robot|yourself)|park|position (?:yourself|the robot)|back|reverse|shift|slide|scoot|strafe|step)\b|"
    # idioms of going: "make your way to", "pop over to", "swing by", "drop by", "take a trip to"
    r"\b(?:(?:make (?:your|its|the robot'?s?) way|(?:pop|hop|nip|zip|swing|run) (?:over|by|round|across|past)|drop by)\b|"
    r"take a (?:trip|drive|walk|ride) (?=to\b)|"
    # the robot's place as the request: "i need the robot at the sofa", "the robot needs to be by the tv"
    r"(?:the )?robot (?:(?:needs? to|has to|should|must|to) )?(?:be )?(?=(?:at|by|near|next to|beside|over by) )|"
    r"(?:you|it) (?:need to|needs to|have to|has to|should|must) be (?=(?:at|by|near|next to|beside|over by) ))"
)


_LEN = r"(\d+(?:\.\d+)?) ?(m|cm|mm|meters?|metres?|centimet(?:er|re)s?|millimet(?:er|re)s?|feet|ft|foot)\b"
# a direction of a relative move, in the robot's frame ("to your left" is the robot's: it is spoken to)
_REL_DIR = (
    r"(forwards?|ahead|straight(?: ahead| on)?|back(?:wards?| up)?|backward|in reverse|reverse|"
    r"(?:to|towards|toward) (?:the |your |its |the robot'?s? )?(?:left|right)(?: side| hand side)?|left|right)"
)
_REL_FILL = (
    r"(?:\s+(?:by|for|about|around|roughly|approximately|another|an extra|a further|further|some))*\s*"
)
_REL_AFTER = re.compile(rf"\b{_REL_DIR}\b{_REL_FILL}{_LEN}")
_REL_BEFORE = re.compile(
    rf"\b{_LEN}(?:\s+(?:further|more|farther|extra))?\s*(?:to the |towards the |to your |to its )?{_REL_DIR}\b"
)
# "back up 50 cm", "reverse two feet", "step back 30 cm": the verb is the direction
_BACK_VERB = re.compile(
    rf"\b(?:back up|back off|back away|reverse|step back|move back|go back){_REL_FILL}{_LEN}"
)
# whose left: the operator's ("to my left") is not the robot's
_OPERATOR_SIDE = re.compile(r"\b(?:to|towards|on) (?:my|our) (?:left|right)\b|\bmy (?:left|right)\b")


def _relative_move(t: str) -> tuple[float, str] | None:
    """ "go 2 metres forward", "back up 50 cm", "straight ahead for 1 m", "a metre to your right": the
    distance in metres and the direction's first letter (f, b, l, r), or None."""
    m = _BACK_VERB.search(t)
    if m is not None:
        val, unit, way = float(m.group(1)), m.group(2), "back"
    else:
        m = _REL_AFTER.search(t)
        if m is not None:
            way, val, unit = m.group(1), float(m.group(2)), m.group(3)
        else:
            m = _REL_BEFORE.search(t)
            if m is None:
                return None
            val, unit, way = float(m.group(1)), m.group(2), m.group(3)
    if re.match(r"\s*(?:from|of|away|clear|short)\b", t[m.end() :]) or re.search(
        r"\b(?:stay(?:ing)?|keep(?:ing)?|stop|remain|hold|standoff|distance|clearance)\b[^,]*$",
        t[: m.start()],
    ):
        return None  # "stay 1 m back from the sofa": a standoff, not a move
    found = lengths(f"{val} {unit}")
    dist = found[0][0] if found else val
    side = re.search(r"\b(left|right)\b", way)
    if side is not None:
        return dist, side.group(1)[0]
    return dist, "b" if re.search(r"\b(?:back|backwards?|backward|reverse)\b", way) else "f"


def _relative_point(ctx: RuleContext, t: str) -> Vec3 | None:
    """ "go 2 metres forward" / "move back 50 cm" / "one metre to the left": a floor point from the robot's pose."""
    move = _relative_move(t)
    robot = ctx.scene.robot
    if move is None or robot is None:
        return None
    dist, way = move
    yaw = robot.yaw + {"l": math.pi / 2, "r": -math.pi / 2, "b": math.pi}.get(way, 0.0)
    x, y, _ = robot.position
    return (round(x + dist * math.cos(yaw), 3), round(y + dist * math.sin(yaw), 3), ctx.scene.bounds.floor_z)


_SPOT = re.compile(r"\b(?:(?:this|that|the|my) (?:spot|point|place|location|position)|here|there)\b")


def _stray_spot(ctx: RuleContext, rest: str) -> bool:
    """ "drive 2 this point" (a recogniser's "to" heard as "two"): a spot word with only a bare number
    beside it and no object word names the marked point, not object 2."""
    if not _SPOT.search(rest):
        return False
    left = _SPOT.sub(" ", rest).split()
    return all(w.isdigit() for w in left) and not re.search(r"\b(?:object|item|number|id|#)\b", rest)


_ROBOT_VERB = (
    r"(?:go|drive|move|head|navigate|travel|roll|run|walk|come|return|get|approach|visit|revisit|inspect|"
    r"examine|scan|rescan|reinspect|patrol|circle|orbit|park|bring|send|take)"
)
_NEGATED = re.compile(
    r"^(?:(?:please|robot|and|so|just|ok|okay)\s+)*(?:(?:you |we |i )?(?:do not|never|not|should not|must not|"
    r"need not|cannot|can not)|(?:can|could|would|will) you (?:please )?not|(?:there is )?no need to|"
    r"(?:you |we )?do not (?:need|have) to|let us not|please do not)\s+(?:ever\s+)?(?:even\s+)?(?:try to\s+)?"
    rf"{_ROBOT_VERB}\b"
)
_CLAUSES = re.compile(r"\s*(?:,|;|\bbut\b|\binstead\b|\brather\b|\band(?= not\b))\s*")


def without_negated_motion(t: str) -> str | None:
    """ "never go near the tv", "do not go to the sofa, go to the tv", "go to the sofa, not the tv": the
    request with its negated robot clauses dropped ("" when nothing is left), or None when no clause
    negates a robot verb or excludes a robot target. A negated clause is never a target: before, "never go
    near the tv" proposed a goal at the tv, and "go to the sofa, not the tv" one at the tv."""
    clauses = [c for c in _CLAUSES.split(t) if c.strip()]
    keep = [c for c in clauses if _NEGATED.match(c) is None]
    if any(re.search(rf"\b{_ROBOT_VERB}\b", c) for c in keep):
        # "go to the sofa, not the tv", "inspect the sofa but not the tv": an excluded target is no target
        keep = [
            c for c in keep if re.match(r"^(?:and )?not (?:the|a|an|this|that|object|number|#|\d)", c) is None
        ]
    if len(keep) == len(clauses):
        return None
    return ", ".join(keep).strip()


# a robot request and a view / memory request in one sentence: "go to the sofa and highlight the tv"
_OTHER_VERB = r"(?:highlight|unhighlight|list|count|describe|remember|note down|make a note|zoom (?:in )?(?:on|to)|focus on|show me)"
_JOINED = re.compile(r"(?:,|\band\b|\bthen\b)\s*(?:then |also |after that |afterwards )?(?:please )?")


def two_requests(t: str) -> ClarifyDecision | None:
    """A robot request joined to a request for another tool: a decision is one call, so one of them would
    be dropped without a word (before, "go to the sofa and highlight the tv" only highlighted, and
    "highlight the cups and then go to the sofa" highlighted the sofa too). Which first is asked."""
    for m in _JOINED.finditer(t):
        left, right = t[: m.start()], t[m.end() :]
        robot_first = re.match(rf"^{_ROBOT_VERB}\b", left.strip()) and re.match(rf"^{_OTHER_VERB}\b", right)
        other_first = re.match(rf"^{_OTHER_VERB}\b", left.strip()) and re.match(rf"^{_ROBOT_VERB}\b", right)
        if robot_first or other_first:
            return ClarifyDecision(
                question="That is two requests and I take one at a time: which should I do first?",
                reason=ClarifyReason.INVALID_ARGUMENTS,
            )
    return None


_TURN = re.compile(
    r"^(?:turn|rotate|spin|pivot|swivel)(?: (?:the robot|yourself|it))?(?: (?:around|left|right|\d+(?:\.\d+)? ?degrees?|"
    r"to the (?:left|right)|clockwise|counter ?clockwise|anti ?clockwise|in place|on the spot|back))+\s*$"
)
_VAGUE_MOVE = re.compile(
    r"\b(?:back up|back off|back away|move back|go back|step back|reverse|move forward|go forward|inch forward|"
    r"move (?:to the )?(?:left|right)|go (?:to the )?(?:left|right)|scoot (?:over|back|forward)|move over|come closer)\b"
    r"(?:\s+(?:a (?:bit|little(?: bit)?|tad|touch|smidge)|slightly|some(?: more)?|a few (?:steps|feet|inches)))?\s*$"
)


def _turn(ctx: RuleContext) -> Decision | None:
    """ "turn around" / "rotate 90 degrees": the robot takes floor goals and objects, no turn in place."""
    if _TURN.match(ctx.text) is None:
        return None
    return NoCallDecision(
        reply="I can't turn the robot in place: I send it to a floor point or an object, and it faces "
        "the object when it gets there. Name the object it should face."
    )


_RESUME = re.compile(
    r"^(?:(?:please|robot|ok|okay|now)\s+)*(?:continue|resume|carry on|keep going|go on|proceed|unpause|restart)"
    r"(?: (?:the |your |that |this )?(?:mission|patrol|inspection|task|job|route|tour|trip|driving|moving|where you left off|"
    r"from where you stopped))?(?: please)?\s*$"
)


def _resume(ctx: RuleContext) -> Decision | None:
    """ "continue" / "resume the patrol": a stopped mission is cancelled, not paused; it is asked again."""
    if _RESUME.match(ctx.text) is None:
        return None
    return NoCallDecision(
        reply="A stopped mission is cancelled, not paused, so I can't resume it: ask for it again "
        "(for example 'patrol the lamp and the tv') and confirm the new proposal."
    )


def _toward(ctx: RuleContext, val: float, unit: str, np_: str) -> Decision:
    """A floor point ``val unit`` from the robot along the line to the object ``np_`` (the object itself
    when that is as far as its standoff or farther)."""
    res = ctx.linker.resolve(_clean_np(np_))
    robot = ctx.scene.robot
    target = ctx.scene.object(res.single) if res.single is not None else None
    if target is None or robot is None:
        return _clarify_target(ctx, res, "move towards")
    found = lengths(f"{val} {unit}")
    dist = found[0][0] if found else val
    x, y, _ = robot.position
    dx, dy = target.centroid[0] - x, target.centroid[1] - y
    gap = math.hypot(dx, dy)
    if gap - dist <= 1.2:  # as far as the object's default standoff, or past it: the object is the goal
        return ToolCallDecision(name="navigate_to", arguments={"object_id": target.id})
    return ToolCallDecision(
        name="navigate_to",
        arguments={
            "point": [round(x + dist * dx / gap, 3), round(y + dist * dy / gap, 3), ctx.scene.bounds.floor_z]
        },
    )


def _navigate(ctx: RuleContext) -> Decision | None:
    t = ctx.text
    m = re.search(_GO, t)
    if m is None:
        return None
    if re.match(r"^(?:what|which|how|where|why|who|is|are|does|do)\b", t) and not re.match(
        r"^(?:can|could|would)\b", t
    ):
        return None
    if _PAST_QUESTION.match(t):
        return None  # "did you go to the sofa", "have you been to the armchair": a question about the past
    if _VAGUE_MOVE.search(t) and not re.search(r"\d", t) and _relative_point(ctx, t) is None:
        # "back up a bit": a relative move needs a distance; guessing one moves the robot somewhere unasked
        if not re.search(r"\b(?:to|towards|toward|into|at|near|by)\b", t):
            return ClarifyDecision(
                question="How far should the robot move? Say a distance, e.g. 'half a metre back'.",
                reason=ClarifyReason.MISSING_ARGUMENT,
            )
    toward = re.search(
        rf"\b{_LEN}\s+(?:further |more |closer )?(?:towards?|toward|in the direction of|closer to|nearer to)\s+(.+)$",
        t,
    )
    if toward is not None and _relative_move(t) is None:
        # "move 2 metres towards the sofa": that far along the line to it, not all the way
        return _toward(ctx, float(toward.group(1)), toward.group(2), toward.group(3))
    if re.search(rf"\b{_LEN}\s+(?:to the )?(?:left|right) of\b|\b{_LEN}\s+behind\b", t):
        # "go 2 m to the left of the sofa": whose left, and where exactly; a goal is asked, not guessed
        return ClarifyDecision(
            question="Where exactly should the robot stop? Point at the spot on the floor, or name an object.",
            reason=ClarifyReason.INVALID_ARGUMENTS,
        )
    rest = t[m.end() :].strip(" ,")
    rest = re.sub(
        r"^(?:the robot|robot|yourself|it|back|over|on|ahead|straight|right|directly|quickly|slowly)\s+",
        "",
        rest,
    )
    # "go stand by the sofa", "go and wait next to the tv": a posture verb before a place is no target
    rest = re.sub(
        r"^(?:and )?(?:stand|wait|sit|stay|park|idle|hang (?:out|around)|be|position (?:yourself|itself))\s+"
        r"(?=(?:over )?(?:by|next to|near|beside|in front of|at|close to|alongside)\b)",
        "",
        rest,
    )
    rest = re.sub(
        r"^(?:over )?(?:to|towards|toward|into|in front of|next to|up to|over to|near|by|in|at|onto|beside|"
        r"close to|alongside)\s+",
        "",
        rest,
    )
    stand = _standoff(t)
    # "move to the window and face the tv": the goal is the window (the robot takes no heading)
    rest = re.sub(
        r"\s*,?\s*\b(?:and |then |and then )(?:face|look at|look towards?|turn (?:to|towards?)|point (?:at|towards?))\b.*$",
        "",
        rest,
    )
    rest = re.sub(
        r"\b(?:and |while |whilst )?(?:stay(?:ing)?|keep(?:ing)?|stop|remain(?:ing)?|hold)\b.*$", "", rest
    ).strip(" ,")
    rest = re.sub(r"\b(?:with|at) (?:a )?(?:standoff|distance|clearance) of .*$", "", rest).strip(" ,")
    rest = re.sub(
        r"\b\d+(?:\.\d+)? (?:m|cm|mm|meters?|metres?|centimet(?:er|re)s?|feet|ft)\b (?:away )?(?:from )?",
        "",
        rest,
    ).strip(" ,")
    args: dict[str, Any] = {}
    legs = [
        p
        for p in re.split(
            r"\s*,?\s*\b(?:and then|then|and after that|after that|and finally|finally)\b\s*,?\s*"
            r"(?:(?:go|head|drive|move|continue|carry on|on)\s+)?(?:(?:on )?(?:to|over to|towards|toward)\s+)?",
            rest,
        )
        if p.strip()
    ]
    if len(legs) > 1 and _relative_move(t) is None:
        # "go to the sofa and then to the tv": one goal would drop the second silently; a patrol visits both
        goals: list[tuple[str, int | str]] = []
        for i, leg in enumerate(legs):
            if _coordinates(leg, ctx.scene.bounds.floor_z) is not None or re.match(r"^-?\d", leg.strip()):
                return ClarifyDecision(
                    question="A patrol visits objects, and a goal is one point: where should the robot go first?",
                    reason=ClarifyReason.INVALID_ARGUMENTS,
                )
            place = _place(ctx, leg)
            if place is not None and ctx.linker.index.match(leg) is None:
                goals.append(("place", place))
                continue
            res = ctx.linker.resolve(_clean_np(leg))
            if res.ambiguous:
                return _clarify_target(ctx, res, "go to")
            if res.single is not None:
                goals.append(("object", res.single))
            elif i == 0:
                return _clarify_target(ctx, res, "go to")  # the first goal is not understood
        if len(goals) > 1 and all(kind == "object" for kind, _g in goals):
            return MissionDecision(name="patrol", arguments={"target_ids": [g for _k, g in goals]})  # type: ignore[arg-type]
        if len(goals) > 1:
            # "go to the sofa and then back to the dock": a patrol takes objects; before, the goal was the
            # dock alone and the sofa was dropped
            return ClarifyDecision(
                question="A patrol visits objects, not named places: where should the robot go first?",
                reason=ClarifyReason.INVALID_ARGUMENTS,
            )
        rest = legs[0]  # "go to the sofa and then come back": one goal, the first
    rel = _relative_point(ctx, t)
    if _OPERATOR_SIDE.search(t) and lengths(t):
        # "move 1 m to my left": the operator's left is not the robot's; ask instead of guessing a frame
        return ClarifyDecision(
            question="Left or right as the robot faces? I move it in its own frame: say 'to the robot's left'.",
            reason=ClarifyReason.INVALID_ARGUMENTS,
        )
    if rel is not None and (
        (len(lengths(t)) > 1 and re.search(r"\b(?:then|and|after that)\b", t))
        or re.search(r"\b(?:then|after that|afterwards)\b", t)
    ):
        # "move left 1 m and then forward 2 m": one goal is one point; the second leg would be dropped
        return ClarifyDecision(
            question="I send one relative move at a time: which first?",
            reason=ClarifyReason.INVALID_ARGUMENTS,
        )
    if rel is not None:
        return ToolCallDecision(name="navigate_to", arguments={"point": list(rel)})
    coords = _coordinates(rest, ctx.scene.bounds.floor_z)
    if coords is not None:
        args["point"] = list(coords)
    else:
        place = _place(ctx, rest)
        if place is not None:
            args["place"] = place
        elif (
            (not rest or MARK_REF.search(rest) or _stray_spot(ctx, rest))
            and ctx.grounded.point is not None
            and ctx.grounded.object_id is None
        ):
            args["point"] = list(ctx.grounded.point)  # "drive to my mark": the operator's marked floor point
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
            alt = _alternatives(ctx, rest, "go to")
            if alt is not None:  # "go to the kettle or the printer": before, the kettle was the goal
                return alt
            res = ctx.linker.resolve(_clean_np(rest))
            if res.single is not None:
                args["object_id"] = res.single
            elif not res.ids and res.point is not None:
                args["point"] = list(res.point)
            else:
                if res.source == "none" and not res.unknown_word:
                    if re.search(r"\b(?:one|ones)\b", rest):
                        return _clarify_target(ctx, res, "go to")  # "the one on the left" with nothing before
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
