"""Shared pieces of the rules router: the parse context, request stripping and slot helpers."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from scene_model import SceneModel, SceneObject, Vec3

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
)
from ._grounding import GroundedReference
from ._lexicon import lengths, singular, singular_phrase
from ._linking import Linker, Resolved, _on

# a phrase that names the floor point the operator marked ("my mark", "the spot I just marked",
# "where I pointed", "the marked location"): the mark is the target, not an object called "mark"
MARK_REF = re.compile(
    r"\b(?:(?:my|the|that|this|your) (?:mark|marker|pin|flag|waypoint)|"
    r"(?:the |that |this |my |a )?(?:marked|selected|chosen|pinned|flagged|indicated) (?:spot|point|place|location|position|goal|area)|"
    r"(?:the |that |this |a )?(?:spot|point|place|location|position|goal|area) (?:that )?(?:i|we) (?:just |have |had )?"
    r"(?:marked|pointed|picked|chose|chosen|selected|set|clicked|tapped|indicated|showed|am pointing|was pointing)|"
    r"where (?:i|we) (?:just |have |had )?(?:marked|pointed|clicked|tapped|indicated|put (?:the |my )?(?:mark|marker|pin)|am pointing|was pointing))\b"
)

_POLITE = re.compile(
    r"^(?:(?:ok(?:ay)?|so|now|hey|hi|robot|agent|assistant|computer|please|kindly|then|and|alright|well)\b[\s,]*)+"
)

_REQUEST = re.compile(
    r"^(?:(?:can|could|would|will) you (?:please )?|i (?:would like|want|need) (?:you )?to |i would like |"
    r"i want |i need |let us |let me |try to |go ahead and |do me a favou?r and |i wonder |"
    r"(?:can|could|would|will) (?:the robot|it) (?:please )?|i would like the robot to |i want the robot to |"
    r"(?:tell|show) me (?=(?:what|where|which|how|if|whether|who)\b))"
)

# "would you mind heading to the tv", "do you mind checking the lamp": a request whose verb is a gerund
_MIND = re.compile(r"^(?:would|do|could|will) you mind (?:please )?(?:just )?(\w+ing)\b")
_VERBS = frozenset(
    """go move drive head navigate travel run roll come get return bring send take park inspect examine scan rescan
    reinspect check look patrol visit revisit approach highlight show list count find locate tell describe give
    zoom focus remember note forget mark stop cancel clear remove add set put circle orbit survey make do have
    swing drop pop pass reverse back shift slide step explain compare measure point save recall label annotate
    walk center centre frame teleport fly read open close pull search spin turn rotate map capture photograph
    record report summarise summarize""".split()
)


def _base_verb(gerund: str) -> str | None:
    """ "heading" -> "head", "driving" -> "drive", "scanning" -> "scan"; None for a word not in ``_VERBS``."""
    stem = gerund[:-3]
    for cand in (stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else ""):
        if cand in _VERBS:
            return cand
    return None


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
        mind = _MIND.match(t2)
        base = _base_verb(mind.group(1)) if mind is not None else None
        if mind is not None and base is not None:
            t2 = base + t2[mind.end() :]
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
        if any(n.startswith("the reference '") for n in res.notes):
            what = (
                ""  # the candidates are the relation's reference ("the cup nearest the lamp"), not the goal
            )
        return ClarifyDecision(
            question=f"Which {labels} do you mean{' to ' + what if what else ''}? I see {len(res.ids)}: {ids}.",
            reason=ClarifyReason.AMBIGUOUS_TARGET,
            candidates=res.ids[:20],
        )
    if res.label and not res.ids:
        return ClarifyDecision(
            question=f"I don't see {res.missing or 'a ' + res.label} in the map. Which object do you mean?",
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
    # a robot's home is its dock: "go home", "return to base", "back to your charging station"
    q = re.sub(
        r"^(?:your |its |the robot s |the )?(?:home(?: base)?|base|home position|charger|charging (?:station|point|base|spot|pad))$",
        "charging dock",
        q,
    )
    q = re.sub(r"\b(?:docking|charging) station\b|\bdocking (?:point|bay|spot)\b", "charging dock", q)
    qw = set(q.split()) - {"area", "place", "spot", "zone", "the", "corner", "side", "of"}
    best: tuple[int, str] | None = None
    tied = False
    for p in ctx.places:
        pl = re.sub(r"^the ", "", p.lower().replace("_", " "))
        if q == pl or singular_phrase(pl) == q:
            return p
        head = q[: -len(pl)]
        if (
            q.endswith(" " + pl)
            and ctx.linker.index.match(head) is None
            and not re.search(
                r"\b(?:near|by|next to|beside|at|closest to|nearest(?: to)?|in front of|behind|of|on|from|"
                r"under|around|towards?)\s*(?:the |a |my |our )?$",
                head,
            )
        ):
            return p  # "the kitchen door"; not "the workbench by the door" (a workbench, near the door)
        pw = set(pl.split()) - {"area", "place", "spot", "zone", "the", "corner", "side", "of"}
        if (
            qw
            and pw
            and (qw <= pw or pw <= qw)
            and ctx.linker.index.match(q) is None
            and not (qw - pw)
            & {"near", "by", "next", "beside", "closest", "nearest", "behind", "under", "around"}
        ):
            score = len(qw & pw)
            if best is None or score > best[0]:
                best, tied = (score, p), False
            elif score == best[0]:
                tied = True  # "the dock" with a loading dock and a charging dock: which, is asked
    return best[1] if best is not None and not tied else None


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
            r"\b(?:stay(?:ing)?|keep(?:ing)?|stop|standoff|distance|away|back|clearance|gap)\b",
            window + " " + tail,
        ):
            return round(val, 4)
        # "park two feet from the armchair", "get within 1 metre of the sofa", "stop 1 m short of the tv"
        if re.match(r"\s*(?:from|short of|clear of|in front of)\b", tail) or (
            re.search(r"\bwithin\s*$", window) and (re.match(r"\s*of\b", tail) or not tail.strip(" ,"))
        ):
            return round(val, 4)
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


def _quality_targets(ctx: RuleContext) -> list[int]:
    bad = []
    for o in ctx.scene.active_objects:
        p = o.quality.psnr_db
        if (p is not None and p < 22.0) or o.coverage < 0.5:
            bad.append((p if p is not None else -1.0, o.id))
    return [i for _p, i in sorted(bad)]


def _relation_holds(relation: str, a: SceneObject, b: SceneObject) -> bool:
    """Whether ``a`` stands in ``relation`` to ``b`` (a coarse geometric check used to pick a reference)."""
    if relation == "on":
        return _on(a, b)
    if relation == "under":
        return _on(b, a)
    if relation == "near":
        return math.dist(a.centroid, b.centroid) < 1.5
    return False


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


_POV = re.compile(
    r"\s*,?\s*\b(?:from my (?:point of view|perspective|side|position|viewpoint)|from where i (?:stand|am)|as i see it|"
    r"from my view|(?:as )?seen from (?:me|here)|from the robot'?s? (?:point of view|perspective|view|viewpoint))\b"
)

_VISUAL = re.compile(
    r"\b(?:colou?r|colou?red|look like|looks like|appearance|shape|material|made of|texture|pattern|written|say|says|"
    r"text on|label on|logo|open|closed|shut|broken|damaged|dirty|clean|empty|full|on or off|turned on|switched on|lit|"
    r"condition|state of the|leaking|what kind of|what type of|what brand|wooden|metal|plastic|glass|see in|visible|"
    r"picture show|in the image|in this view|can you see|do you see|what am i looking at|holding|wearing|read|"
    r"damage|scratch\w*|crack\w*|dent\w*|stain\w*|rust\w*|light on|lights on|plugged in)\b"
)


def _plural_class(ctx: RuleContext, phrase: str) -> str | None:
    """The scene label of a plural class phrase ("the chairs", "tables"), or None."""
    hit = ctx.linker.index.match(phrase)
    if hit is None:
        return None
    toks = phrase.split()[hit[2] : hit[3]]
    if not toks or toks[-1] == singular(toks[-1]):
        return None
    return ctx.linker.label_of(hit[0])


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
