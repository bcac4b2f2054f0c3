"""Referring expressions: "the second chair from the left", "the red cup on the table", "the book
closest to the window" -> ranked objects of the Scene Model, with the score of every predicate.

Grammar (after normalisation, see docs/router.md):

    expression := [det] modifier* head post* relation*
    modifier   := ordinal | superlative | colour | size adjective
    head       := a class word of the scene (exact label > synonym > hypernym), "one", "thing", "object"
    post       := "from the left" | "on the left" | "on my right" | "in the middle" | "closest to me" ...
    relation   := ("nearest" | "closest" | "near" | "next to" | "beside" | "by" | "on" | "under" |
                   "left of" | "right of" | "in front of" | "behind" | "farthest from") reference
                | "between" reference "and" reference
    reference  := "me" | "the robot" | a named place | an expression

Evaluation is deterministic: the head gives the pool; colours filter it (the objects' measured colour
attribute); relations filter (on, under, left of, in front of, ...) and rank (by distance to the
reference); ordinals and superlatives rank. The best candidate wins when the runner-up is outside the
ranking's margin; otherwise the result is ambiguous and the router asks, listing the candidates.
Left and right are the viewer's (the operator's headset pose when known, else the robot camera's).
Doors and windows of the evaluation layouts are named places (points), not map objects: a reference
phrase is looked up as a named place first when it names one exactly, then as an object.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from rapidfuzz import fuzz

from scene_model import SceneObject, Vec3

from ._lexicon import ORDINALS, singular, sound_skeleton

if TYPE_CHECKING:
    from ._linking import LabelIndex, Viewer

# colour words -> the Scene Model's colour names (scene_model.COLOR_NAMES)
COLOR_WORDS: dict[str, str] = {
    "red": "red", "crimson": "red", "scarlet": "red", "maroon": "red", "burgundy": "red",
    "orange": "orange", "amber": "orange",
    "yellow": "yellow", "gold": "yellow", "golden": "yellow", "mustard": "yellow",
    "green": "green", "olive": "green", "lime": "green", "emerald": "green",
    "blue": "blue", "navy": "blue", "turquoise": "blue", "cyan": "blue", "teal": "blue", "azure": "blue",
    "purple": "purple", "violet": "purple", "lilac": "purple", "lavender": "purple",
    "pink": "pink", "magenta": "pink", "rose": "pink",
    "brown": "brown", "wooden": "brown", "wood": "brown", "tan": "brown", "chocolate": "brown", "beige": "brown",
    "black": "black", "dark": "black", "charcoal": "black",
    "white": "white", "cream": "white", "ivory": "white",
    "grey": "grey", "gray": "grey", "silver": "grey", "greyish": "grey", "grayish": "grey", "metal": "grey",
}  # fmt: skip
# speech recognisers' homophones, accepted only right before a class word ("the read cup")
_COLOR_HOMOPHONES = {"read": "red", "blew": "blue", "great": "grey", "whit": "white", "braun": "brown"}

_BIG = {"big", "large", "huge", "bigger", "larger", "biggest", "largest", "giant", "massive"}
_SMALL = {"small", "little", "tiny", "smaller", "smallest", "mini", "littlest"}
_TALL = {"tall", "taller", "tallest"}
_SHORT = {"short", "shorter", "shortest", "low"}
_HIGH = {"highest", "topmost", "uppermost", "higher"}
_LOWEST = {"lowest", "bottommost", "lower"}

_PRONOUN_HEADS = {"one", "ones", "thing", "things", "object", "objects", "item", "items"}

Kind = Literal["near", "farthest", "on", "under", "left_of", "right_of", "in_front_of", "behind", "between"]

# relation words, longest first; each maps to a relation kind
_REL_WORDS: tuple[tuple[str, Kind], ...] = (
    ("to the left of", "left_of"),
    ("to the right of", "right_of"),
    ("on the left of", "left_of"),
    ("on the right of", "right_of"),
    ("left of", "left_of"),
    ("right of", "right_of"),
    ("in front of", "in_front_of"),
    ("on top of", "on"),
    ("sitting on", "on"),
    ("lying on", "on"),
    ("resting on", "on"),
    ("standing on", "on"),
    ("farthest from", "farthest"),
    ("furthest from", "farthest"),
    ("farthest away from", "farthest"),
    ("furthest away from", "farthest"),
    ("nearest to", "near"),
    ("closest to", "near"),
    ("next to", "near"),
    ("close to", "near"),
    ("near to", "near"),
    ("nearest", "near"),
    ("closest", "near"),
    ("nearer", "near"),
    ("closer to", "near"),
    ("near", "near"),
    ("beside", "near"),
    ("besides", "near"),
    ("by", "near"),
    ("at", "near"),
    ("alongside", "near"),
    ("underneath", "under"),
    ("beneath", "under"),
    ("below", "under"),
    ("under", "under"),
    ("on", "on"),
    ("onto", "on"),
    ("atop", "on"),
    ("above", "on"),
    ("behind", "behind"),
    ("between", "between"),
)
_REL_RE = re.compile(r"\b(" + "|".join(re.escape(w) for w, _k in _REL_WORDS) + r")\b")
_REL_KIND = dict(_REL_WORDS)

_OPERATOR = {
    "me",
    "us",
    "myself",
    "the operator",
    "operator",
    "my position",
    "where i am",
    "where i stand",
    "here",
}
_ROBOT = {"you", "yourself", "the robot", "robot", "the robots position", "your position"}

# "on the left", "on my right", "to your left", "at the far left": a side of the view, not a relation
_SIDE_RE = re.compile(
    r"\b(?:on|to|at|towards?|in) (?:the |my |our |your )?(?:far |very )?(left|right)(?: hand)?(?: side| end)?\b(?! of)"
)
_FROM_RE = re.compile(r"\bfrom (?:the |my |our )?(left|right|front|back|door|window|wall|end)\b|\bfrom (.+)$")
_ID_RE = re.compile(
    r"(?:\b(?:object|item|id|number|no|instance)s?\s*#?\s*|#\s*)(\d+)\b|^(?:the )?[a-z ]+? (\d+)$"
)
_MIDDLE_RE = re.compile(r"\b(?:in the )?(?:middle|center|centre|central)(?: one)?\b")


@dataclass
class Candidate:
    """One object and the scores of the predicates it was tested on (1.0 = holds fully)."""

    id: int
    score: float
    predicates: dict[str, float] = field(default_factory=dict)


@dataclass
class Reference:
    """What a relation's second phrase denotes: objects, a named place, the operator or the robot."""

    text: str
    kind: Literal["object", "place", "operator", "robot", "none"]
    ids: list[int] = field(default_factory=list)
    point: Vec3 | None = None
    ambiguous: bool = False


@dataclass
class ParsedExpression:
    head: str | None = None
    labels: set[str] = field(default_factory=set)
    tier: str = ""
    colors: list[str] = field(default_factory=list)
    size: str | None = None  # big / small / tall / short / high / low
    ordinal: int | None = None
    last: bool = False
    direction: str | None = None  # left / right / near / far / reference text
    superlative: str | None = None  # nearest / farthest / leftmost / rightmost / middle / worst / best ...
    relations: list[tuple[Kind, str]] = field(default_factory=list)
    plural: bool = False


@dataclass
class ReferringResult:
    """The outcome: ``unique`` (candidates[0] is the answer), ``ambiguous`` (the leading candidates are
    within the margin), ``none`` (nothing matches: ``missing`` names what), ``no_head`` (no class word)."""

    status: Literal["unique", "ambiguous", "none", "no_head"]
    candidates: list[Candidate] = field(default_factory=list)
    label: str | None = None
    missing: str | None = None
    parsed: ParsedExpression = field(default_factory=ParsedExpression)
    notes: list[str] = field(default_factory=list)
    tied: list[int] = field(default_factory=list)

    @property
    def best(self) -> int | None:
        return self.candidates[0].id if self.status == "unique" and self.candidates else None


def _xy_dist(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def box_gap(o: SceneObject, p: Vec3) -> float:
    """Horizontal distance from a point to the object's box (0 inside its footprint)."""
    lo, hi = o.aabb.min, o.aabb.max
    dx = max(lo[0] - p[0], 0.0, p[0] - hi[0])
    dy = max(lo[1] - p[1], 0.0, p[1] - hi[1])
    return math.hypot(dx, dy)


def _footprint_overlap(a: SceneObject, b: SceneObject) -> float:
    """Fraction of ``a``'s footprint inside ``b``'s footprint."""
    ax = max(0.0, min(a.aabb.max[0], b.aabb.max[0]) - max(a.aabb.min[0], b.aabb.min[0]))
    ay = max(0.0, min(a.aabb.max[1], b.aabb.max[1]) - max(a.aabb.min[1], b.aabb.min[1]))
    area = max(1e-9, (a.aabb.max[0] - a.aabb.min[0]) * (a.aabb.max[1] - a.aabb.min[1]))
    return ax * ay / area


def support_chain(
    top: SceneObject, base: SceneObject, lookup: Callable[[int], SceneObject | None] | None
) -> bool:
    """``base`` is under ``top`` through the objects' support attributes (at most three steps)."""
    cur: SceneObject | None = top
    for _ in range(3):
        if lookup is None or cur is None or cur.attributes is None or cur.attributes.support is None:
            return False
        nxt = cur.attributes.support.object_id
        if nxt is None:
            return False
        if nxt == base.id:
            return True
        cur = lookup(nxt)
    return False


def rests_on(
    top: SceneObject, base: SceneObject, lookup: Callable[[int], SceneObject | None] | None = None
) -> float:
    """How well ``top`` rests on ``base`` (0..1): 1 when the support attribute names it, 0.9 through a
    chain of supports, else the boxes' test (``top``'s bottom within 20 cm of ``base``'s top, footprints
    overlapping), scaled by 0.8 when the attribute names another base."""
    att = top.attributes.support if top.attributes is not None else None
    if att is not None and att.object_id is not None:
        if att.object_id == base.id:
            return 1.0
        if support_chain(top, base, lookup):
            return 0.9  # the cup on the tray on the table is on the table
        return 0.8 * _box_on(top, base)  # touching another base too (the cup half on the book)
    return _box_on(top, base)


def _box_on(top: SceneObject, base: SceneObject) -> float:
    """The boxes' test: ``top``'s bottom within 20 cm of ``base``'s top and their footprints overlapping."""
    if top.id == base.id or top.centroid[2] <= base.centroid[2]:
        return 0.0
    gap = abs(top.aabb.min[2] - base.aabb.max[2])
    if gap > 0.2:
        return 0.0
    ov = _footprint_overlap(top, base)
    if ov <= 0.0:
        return 0.0
    return min(1.0, ov + 0.3) * (1.0 - gap / 0.4)


def _volume(o: SceneObject) -> float:
    s = o.aabb.size
    return s[0] * s[1] * s[2]


def object_color(o: SceneObject) -> tuple[str, float] | None:
    """The object's dominant colour name and confidence (the Scene Model attribute), or None."""
    if o.attributes is None or o.attributes.color is None:
        return None
    return o.attributes.color.name, o.attributes.color.confidence


class ReferringResolver:
    """Evaluates referring expressions on one Scene Model (through the linker's label index)."""

    def __init__(
        self,
        index: LabelIndex,
        viewer: Viewer,
        *,
        places: Mapping[str, Vec3] | None = None,
        operator_position: Vec3 | None = None,
        robot_position: Vec3 | None = None,
        objects_of: Callable[[str], Reference] | None = None,
    ) -> None:
        self.index = index
        self.scene = index.scene
        self.viewer = viewer
        self.places = {k.lower().strip(): v for k, v in (places or {}).items()}
        self.operator_position = operator_position if operator_position is not None else viewer.position
        self.robot_position = robot_position if robot_position is not None else viewer.position
        self.objects_of = objects_of
        # the objects the last turn named or returned: "the one on the left" after "list the chairs" is one of
        # them, never any object in the map
        self.group: Sequence[int] = ()

    # -- parsing -------------------------------------------------------------------------------
    def parse(self, phrase: str) -> ParsedExpression:
        p = re.sub(r"\s+", " ", phrase.lower()).strip(" ,?.")
        out = ParsedExpression()
        rel = self._first_relation(p)
        head_part = p[: rel.start()] if rel is not None else p
        rest = p[rel.start() :] if rel is not None else ""
        # "the closest chair to the door": the superlative sits before the head
        m = re.match(r"^(.*?)\b(nearest|closest|farthest|furthest)\s+(.+?)\s+(to|from)\s+(.+)$", p)
        if m is not None and self.index.match(m.group(3)) is not None:
            kind: Kind = "near" if m.group(2) in {"nearest", "closest"} else "farthest"
            head_part = f"{m.group(1)}{m.group(3)}"
            rest = ""
            out.relations.append((kind, m.group(5).strip()))
        hit = self.index.match(head_part) or self._sounds_like(head_part)
        if hit is None:
            # "the one by the window", "something on the table": a pronoun head, every object is a candidate
            pron = next((w for w in head_part.split() if w in _PRONOUN_HEADS), None)
            if pron is None and not re.search(
                r"\b(?:what|whatever|anything|something|everything)\b", head_part
            ):
                return out
            out.head = pron or "object"
            out.labels = {o.label.lower() for o in self.scene.active_objects}
            out.tier = "any"
            out.plural = pron is not None and pron.endswith("s")
            pre, post = head_part.split(), []
        else:
            labels, word, s, e = hit
            out.head, out.labels, out.tier = word, labels, self.index.tier_of(word)
            toks = head_part.split()
            pre, post = toks[:s], toks[e:]
            out.plural = any(t != singular(t) for t in toks[s:e])
        self._modifiers(pre, out, before_head=True)
        self._post(" ".join(post), out)
        if rest:
            self._relations(rest, out)
        return out

    def _first_relation(self, p: str) -> re.Match[str] | None:
        for m in _REL_RE.finditer(p):
            word = m.group(1)
            tail = p[m.end() :].strip()
            if word in {"nearest", "closest"} and not tail:
                continue  # "the chair nearest": a superlative
            if word in {"nearest", "closest", "nearer"} and not self._has_head(p[: m.start()]):
                continue  # "the nearest chair (to the door)": a superlative before the head
            if word in {"on", "to", "at", "in"} and re.match(
                r"(?:the |my |our |your )?(?:far |very )?(?:left|right)\b(?! of)", tail
            ):
                continue  # "on the left": a side of the view
            if word == "at" and re.match(
                r"(?:the )?(?:far )?(?:end|back|front|middle|center|centre)\b", tail
            ):
                continue
            if word == "on" and re.match(r"(?:the )?(?:floor|ground)\b", tail):
                return m
            if not tail:
                continue
            return m
        return None

    def _sounds_like(self, text: str) -> tuple[set[str], str, int, int] | None:
        """A misheard class word: a word (or two run together) whose consonant skeleton is one edit
        from exactly one of the scene's labels ("the tallest battle" -> bottle)."""
        toks = text.split()
        skel: dict[str, set[str]] = {}
        for lab in self.index.by_label:
            skel.setdefault(sound_skeleton(lab.replace(" ", "")), set()).add(lab)
            last = lab.split()[-1]
            if " " in lab and len(last) >= 4:
                skel.setdefault(sound_skeleton(last), set()).add(lab)
        spans = []
        for n in (2, 1):
            for i in range(len(toks) - n + 1):
                span = toks[i : i + n]
                if any(t in _NOT_HEADS or len(t) < 2 for t in span) or (n == 1 and len(span[0]) < 3):
                    continue
                sk = sound_skeleton("".join(span))
                if len(sk) >= 2:
                    spans.append((i, i + n, "".join(span), sk))
        # an exact skeleton first ("cabin it" = cabinet), then one edit, the closest spelling deciding
        for i, e, _word, sk in spans:
            labels = skel.get(sk)
            if labels and len(labels) == 1:
                return labels, next(iter(labels)), i, e
        for i, e, word, sk in spans:
            if len(sk) < 3:
                continue
            near = {lab for k, labs in skel.items() if _one_edit(sk, k) for lab in labs}
            lead = [
                lab for lab in near if " " in lab and toks[max(0, i - lab.count(" ")) : i] == lab.split()[:-1]
            ]
            if len(lead) == 1:  # "side cable" -> side table: the label's other words are there
                return {lead[0]}, lead[0], i - lead[0].count(" "), e
            if len(near) == 1:
                return near, next(iter(near)), i, e
            if len(near) > 1:
                ranked = sorted(((fuzz.ratio(word, lab.replace(" ", "")), lab) for lab in near), reverse=True)
                if ranked[0][0] >= 60 and ranked[0][0] - ranked[1][0] >= 10:
                    return {ranked[0][1]}, ranked[0][1], i, e
        return None

    def _has_head(self, text: str) -> bool:
        return self.index.match(text) is not None or any(w in _PRONOUN_HEADS for w in text.split())

    def _modifiers(self, words: Sequence[str], out: ParsedExpression, *, before_head: bool) -> None:
        for i, w in enumerate(words):
            nxt_is_head = before_head and i == len(words) - 1
            if w in COLOR_WORDS:
                if w in {"dark", "metal", "wood", "wooden"} and not nxt_is_head and i + 1 < len(words):
                    continue  # "dark blue": the hue decides
                out.colors.append(COLOR_WORDS[w])
            elif nxt_is_head and w in _COLOR_HOMOPHONES:
                out.colors.append(_COLOR_HOMOPHONES[w])
            elif w in ORDINALS:
                out.ordinal = ORDINALS[w]
            elif w == "last":
                out.last = True
            elif w in {"leftmost", "left"}:
                out.superlative = "leftmost" if out.ordinal is None else out.superlative
                if out.ordinal is not None:
                    out.direction = "left"
            elif w in {"rightmost", "right"}:
                out.superlative = "rightmost" if out.ordinal is None else out.superlative
                if out.ordinal is not None:
                    out.direction = "right"
            elif w in {"nearest", "closest", "nearer", "closer"}:
                out.superlative = "nearest"
            elif w in {"farthest", "furthest", "farther", "further", "far", "distant"}:
                out.superlative = "farthest"
            elif w in {"middle", "center", "centre", "central"}:
                out.superlative = "middle"
            elif w in _BIG:
                out.size = "big"
            elif w in _SMALL:
                out.size = "small"
            elif w in _TALL:
                out.size = "tall"
            elif w in _SHORT:
                out.size = "short"
            elif w in _HIGH:
                out.size = "high"
            elif w in _LOWEST:
                out.size = "low"
            elif w in {"worst", "blurriest", "poorest", "ugliest"}:
                out.superlative = "worst"
            elif w in {"best", "sharpest", "clearest"}:
                out.superlative = "best"
        joined = " ".join(words)
        if re.search(
            r"\b(?:lowest|worst|poorest) (?:quality|psnr)\b|\bleast (?:covered|scanned|observed)\b", joined
        ):
            out.size = None
            out.superlative = "worst"
        if re.search(r"\b(?:highest|best) (?:quality|psnr)\b|\bmost (?:covered|scanned|observed)\b", joined):
            out.size = None
            out.superlative = "best"

    def _post(self, post: str, out: ParsedExpression) -> None:
        if not post:
            return
        self._modifiers(post.split(), out, before_head=False)
        side = _SIDE_RE.search(post)
        if side is not None:
            if out.ordinal is not None:
                out.direction = side.group(1)
            else:
                out.superlative = "leftmost" if side.group(1) == "left" else "rightmost"
                # "the last chair on the right" is the outermost on the right, not the last counted from it
                out.last = False
            post = post[: side.start()] + post[side.end() :]
        frm = _FROM_RE.search(post)
        if frm is not None and (out.ordinal is not None or out.last):
            word = frm.group(1) or (frm.group(2) or "").strip()
            if word in {"left", "right"}:
                out.direction = word
            elif word in {"front"}:
                out.direction = "near"
            elif word in {"back"}:
                out.direction = "far"
            elif word:
                out.direction = "ref:" + re.sub(r"^(?:the|my|our) ", "", word)
            post = post[: frm.start()]
        if _MIDDLE_RE.search(post):
            out.superlative = "middle"
        if re.search(r"\b(?:with the )?(?:lowest|worst|poorest) (?:quality|psnr|coverage)\b", post):
            out.superlative = "worst"

    def _relations(self, rest: str, out: ParsedExpression) -> None:
        m = _REL_RE.match(rest)
        if m is None:
            return
        kind = _REL_KIND[m.group(1)]
        tail = rest[m.end() :].strip(" ,")
        # "to the left of", "nearest to": the relation word's own "to"
        tail = re.sub(r"^(?:to|from|of)\b\s*", "", tail) if kind in {"near", "farthest"} else tail
        if kind == "between":
            parts = re.split(r"\band\b", tail, maxsplit=1)
            if len(parts) == 2:
                out.relations.append(("between", parts[0].strip() + " | " + parts[1].strip()))
            return
        if not tail:
            return
        out.relations.append((kind, tail))

    # -- references ----------------------------------------------------------------------------
    def place_point(self, text: str) -> Vec3 | None:
        """A named place the phrase names: its exact name, or its distinctive words."""
        q = re.sub(r"^(?:the|a|an|my|our)\s+", "", text.strip()).strip()
        if not q:
            return None
        if q in self.places:
            return self.places[q]
        qs = " ".join(singular(w) for w in q.split())
        for name, pt in self.places.items():
            if qs == " ".join(singular(w) for w in name.split()):
                return pt
        generic = {"area", "place", "spot", "zone", "corner", "side", "of", "the"}
        qw = set(qs.split()) - generic
        best: tuple[int, Vec3] | None = None
        for name, pt in self.places.items():
            pw = set(name.split()) - generic
            if qw and pw and (qw <= pw or pw <= qw) and self.index.match(q) is None:
                score = len(qw & pw)
                if best is None or score > best[0]:
                    best = (score, pt)
        return best[1] if best is not None else None

    def reference(self, text: str) -> Reference:
        t = text.strip(" ,?")
        bare = re.sub(r"^(?:the|a|an)\s+", "", t)
        if t in _OPERATOR or bare in _OPERATOR:
            return Reference(t, "operator", point=self.operator_position)
        if t in _ROBOT or bare in _ROBOT:
            return Reference(t, "robot", point=self.robot_position)
        exact = self.places.get(bare)
        if exact is not None:
            return Reference(t, "place", point=exact)
        m = _ID_RE.search(t)
        if m is not None:
            o = self.scene.object(int(m.group(1) or m.group(2)))
            if o is not None and o.status.value == "active":
                return Reference(t, "object", ids=[o.id])
            return Reference(t, "none")
        res = self.resolve(t)
        if res.status == "unique" and res.best is not None:
            return Reference(t, "object", ids=[res.best])
        if res.status == "ambiguous":
            return Reference(
                t,
                "object",
                ids=[c.id for c in res.candidates if c.id in res.tied] or [c.id for c in res.candidates],
                ambiguous=True,
            )
        pt = self.place_point(t)
        if pt is not None:
            return Reference(t, "place", point=pt)
        if res.status == "no_head" and self.objects_of is not None:
            return self.objects_of(t)
        return Reference(t, "none")

    # -- evaluation ----------------------------------------------------------------------------
    def resolve(self, phrase: str) -> ReferringResult:
        parsed = self.parse(phrase)
        if parsed.head is None:
            return ReferringResult(status="no_head", parsed=parsed)
        pool = self.index.objects(parsed.labels) if parsed.tier != "any" else list(self.scene.active_objects)
        if parsed.tier == "any" and parsed.head in {"one", "ones"}:
            # "the one on the left", "the middle one": a pronoun for an earlier noun, one of the objects the
            # last turn listed; with none, only a relation says which ("the one next to the lamp") and an
            # order or side alone names none (before, the leftmost object of the whole map)
            if re.search(r"\b(?:other|another|else|different)\b", phrase):
                return ReferringResult(status="no_head", parsed=parsed)  # "the other one": which, is asked
            if len(set(self.group)) >= 2:
                members = set(self.group)
                pool = [o for o in pool if o.id in members]
            elif not parsed.relations:
                return ReferringResult(status="no_head", parsed=parsed)
        label = self._label(parsed, pool)
        if not pool:
            return ReferringResult(status="none", label=label, missing=f"a {label}", parsed=parsed)
        cands = {o.id: Candidate(o.id, 1.0, {"label": 1.0 if parsed.tier == "exact" else 0.8}) for o in pool}
        objs = {o.id: o for o in pool}
        notes: list[str] = []
        # colours: a filter on the measured colour attribute
        if parsed.colors:
            known = [o for o in pool if object_color(o) is not None]
            if known:
                keep = []
                for o in pool:
                    col = object_color(o)
                    if col is not None and col[0] in parsed.colors:
                        cands[o.id].predicates["color"] = col[1]
                        keep.append(o)
                if not keep:
                    return ReferringResult(
                        status="none",
                        label=label,
                        missing=f"a {' '.join(parsed.colors)} {label}",
                        parsed=parsed,
                    )
                pool = keep
            else:
                notes.append("the map has no colour for these objects")
        # relations: filters and a distance ranking
        rank: list[tuple[float, int]] | None = None
        margin = 0.0
        for kind, ref_text in parsed.relations:
            got = self._relation(kind, ref_text, pool, cands)
            if isinstance(got, ReferringResult):
                got.label = got.label or label
                got.parsed = parsed
                return got
            pool, rank, margin = got
            if not pool:
                return ReferringResult(
                    status="none",
                    label=label,
                    missing=f"a {label} {kind.replace('_', ' ')} {ref_text}",
                    parsed=parsed,
                )
        # ordinals and superlatives rank the remaining pool
        ordered = self._ordinal(parsed, pool)
        if ordered is not None:
            if isinstance(ordered, ReferringResult):
                ordered.label = label
                ordered.parsed = parsed
                return ordered
            rank, margin = ordered
        sup = self._superlative(parsed, pool)
        if sup is not None:
            rank, margin = sup
        if rank is None:
            ranked = sorted(pool, key=lambda o: o.id)
            out = [cands[o.id] for o in ranked]
            if len(out) == 1:
                return ReferringResult(
                    status="unique", candidates=out, label=label, parsed=parsed, notes=notes
                )
            return ReferringResult(
                status="ambiguous",
                candidates=out,
                label=label,
                parsed=parsed,
                notes=notes,
                tied=[c.id for c in out],
            )
        rank.sort()
        keyed = {oid: k for k, oid in rank}
        out = [cands[oid] for _k, oid in rank]
        for c in out:
            c.score = round(math.prod(c.predicates.values()), 4)
        top = rank[0][0]
        tied = [oid for k, oid in rank if k - top <= margin]
        del keyed, objs
        if len(tied) == 1:
            return ReferringResult(status="unique", candidates=out, label=label, parsed=parsed, notes=notes)
        return ReferringResult(
            status="ambiguous", candidates=out, label=label, parsed=parsed, notes=notes, tied=tied
        )

    def _label(self, parsed: ParsedExpression, pool: Sequence[SceneObject]) -> str:
        if parsed.tier == "any" or not parsed.labels:
            return "object"
        if len(parsed.labels) == 1:
            return next(iter(parsed.labels))
        if parsed.head is not None and parsed.head in parsed.labels:
            return parsed.head
        return parsed.head or sorted(parsed.labels)[0]

    def _relation(
        self, kind: Kind, ref_text: str, pool: list[SceneObject], cands: dict[int, Candidate]
    ) -> tuple[list[SceneObject], list[tuple[float, int]] | None, float] | ReferringResult:
        if kind == "between":
            a_text, b_text = ref_text.split(" | ", 1)
            ra, rb = self.reference(a_text), self.reference(b_text)
            pa, pb = self._point(ra), self._point(rb)
            if pa is None or pb is None:
                bad = a_text if pa is None else b_text
                return self._ref_failure(ra if pa is None else rb, bad)
            excl = set(ra.ids) | set(rb.ids)
            scored = []
            for o in pool:
                if o.id in excl:
                    continue
                d, t = _segment_dist(o.centroid, pa, pb)
                if not 0.0 <= t <= 1.0:
                    continue
                cands[o.id].predicates["between"] = round(math.exp(-d), 4)
                scored.append((d, o.id))
            keep = [o for o in pool if any(o.id == i for _d, i in scored)]
            return keep, scored, 0.25
        ref = self.reference(ref_text)
        if kind in {"on", "under"} and re.fullmatch(r"(?:the )?(?:floor|ground)", ref_text.strip()):
            floor = self.scene.bounds.floor_z
            keep = [o for o in pool if (abs(o.aabb.min[2] - floor) < 0.15) == (kind == "on")]
            for o in keep:
                cands[o.id].predicates[kind] = 1.0
            return keep, None, 0.0
        if ref.kind == "none" or (ref.ambiguous and kind not in {"on", "under"}):
            return self._ref_failure(ref, ref_text)
        if kind in {"on", "under"}:
            bases = [b for i in ref.ids if (b := self.scene.object(i)) is not None]
            if not bases:  # on a place: near it
                kind = "near"
            else:
                keep = []
                for o in pool:
                    if o.id in ref.ids:
                        continue
                    s = max(
                        rests_on(o, b, self.scene.object)
                        if kind == "on"
                        else rests_on(b, o, self.scene.object)
                        for b in bases
                    )
                    if s > 0.0:
                        cands[o.id].predicates[kind] = round(s, 4)
                        keep.append(o)
                # ranked by how well it rests there: the cup standing on the book before the one that
                # touches its corner; supports named by the map (1.0) tie with each other
                return keep, [(-cands[o.id].predicates[kind], o.id) for o in keep], 0.15
        p = self._point(ref)
        assert p is not None
        ref_obj = self.scene.object(ref.ids[0]) if ref.ids else None
        pool = [o for o in pool if ref_obj is None or o.id != ref_obj.id]
        if kind in {"left_of", "right_of"}:
            side = 1.0 if kind == "right_of" else -1.0
            lat = self.viewer.lateral(p)
            pool = [o for o in pool if side * (self.viewer.lateral(o.centroid) - lat) > 0.05]
        elif kind in {"in_front_of", "behind"}:
            depth = self._depth(p)
            side = -1.0 if kind == "in_front_of" else 1.0
            pool = [o for o in pool if side * (self._depth(o.centroid) - depth) > 0.05]
        sign = -1.0 if kind == "farthest" else 1.0
        scored = []
        for o in pool:
            d = self._distance(o, p, ref_obj)
            cands[o.id].predicates[kind] = round(math.exp(-d) if sign > 0 else 1 - math.exp(-d), 4)
            scored.append((sign * d, o.id))
        top = min((abs(k) for k, _i in scored), default=0.0)
        return pool, scored, _distance_margin(top)

    def _ref_failure(self, ref: Reference, text: str) -> ReferringResult:
        if ref.ambiguous:
            # the candidates are the reference's ("the cup closest to the lamp", three lamps): so is the label
            labels = {o.label for o in (self.scene.object(i) for i in ref.ids) if o is not None}
            return ReferringResult(
                status="ambiguous",
                candidates=[Candidate(i, 0.0) for i in ref.ids],
                tied=list(ref.ids),
                notes=[f"the reference '{text}' is ambiguous"],
                label=labels.pop() if len(labels) == 1 else "object",
            )
        return ReferringResult(status="none", missing=text)

    def _point(self, ref: Reference) -> Vec3 | None:
        if ref.point is not None:
            return ref.point
        if len(ref.ids) == 1:
            o = self.scene.object(ref.ids[0])
            return o.centroid if o is not None else None
        return None

    def _distance(self, o: SceneObject, p: Vec3, ref_obj: SceneObject | None) -> float:
        """Horizontal distance between the object and the reference: box to box for objects, box to
        point for places and people."""
        if ref_obj is None:
            return 0.5 * box_gap(o, p) + 0.5 * _xy_dist(o.centroid, p)
        dx = max(ref_obj.aabb.min[0] - o.aabb.max[0], 0.0, o.aabb.min[0] - ref_obj.aabb.max[0])
        dy = max(ref_obj.aabb.min[1] - o.aabb.max[1], 0.0, o.aabb.min[1] - ref_obj.aabb.max[1])
        return 0.5 * math.hypot(dx, dy) + 0.5 * _xy_dist(o.centroid, ref_obj.centroid)

    def _depth(self, p: Vec3) -> float:
        v = self.viewer
        return (p[0] - v.position[0]) * math.cos(v.yaw) + (p[1] - v.position[1]) * math.sin(v.yaw)

    def _ordinal(
        self, parsed: ParsedExpression, pool: list[SceneObject]
    ) -> tuple[list[tuple[float, int]], float] | ReferringResult | None:
        if parsed.ordinal is None and not parsed.last:
            return None
        d = parsed.direction or ("left" if parsed.superlative not in {"rightmost"} else "right")
        if parsed.superlative == "rightmost":
            d = "right"
        key: Callable[[SceneObject], float]
        if d == "left":
            key = lambda o: self.viewer.lateral(o.centroid)  # noqa: E731
        elif d == "right":
            key = lambda o: -self.viewer.lateral(o.centroid)  # noqa: E731
        elif d in {"near", "far"}:
            here = self.robot_position
            key = (
                (lambda o: _xy_dist(o.centroid, here))
                if d == "near"
                else (lambda o: -_xy_dist(o.centroid, here))
            )
        else:
            ref = self.reference(d[4:])
            pt = self._point(ref)
            if pt is None:
                return self._ref_failure(ref, d[4:])
            ref_obj = self.scene.object(ref.ids[0]) if ref.ids else None
            key = lambda o: self._distance(o, pt, ref_obj)  # noqa: E731
        parsed.superlative = None
        order = sorted(pool, key=lambda o: (key(o), o.id))
        k = (parsed.ordinal or 1) - 1
        if parsed.last:
            order.reverse()
        if k >= len(order):
            return ReferringResult(
                status="ambiguous" if order else "none",
                candidates=[Candidate(o.id, 0.0) for o in order],
                tied=[o.id for o in order],
                notes=[f"there are only {len(order)}"],
            )
        # rank by the distance from the k-th position; neighbours closer than 10 cm are a tie
        pos = key(order[k])
        out = [(abs(key(o) - pos), o.id) for o in order]
        return out, 0.1 if len(order) > 1 else 0.0

    def _superlative(
        self, parsed: ParsedExpression, pool: list[SceneObject]
    ) -> tuple[list[tuple[float, int]], float] | None:
        s, size = parsed.superlative, parsed.size
        if s is None and size is None:
            return None
        if len(pool) <= 1:
            return [(0.0, o.id) for o in pool], 0.0
        lat = self.viewer.lateral
        here = self.robot_position
        if s == "leftmost":
            return [(lat(o.centroid), o.id) for o in pool], 0.15
        if s == "rightmost":
            return [(-lat(o.centroid), o.id) for o in pool], 0.15
        if s in {"nearest", "farthest"}:
            sign = 1.0 if s == "nearest" else -1.0
            ds = [(sign * (0.5 * box_gap(o, here) + 0.5 * _xy_dist(o.centroid, here)), o.id) for o in pool]
            return ds, _distance_margin(min(abs(k) for k, _i in ds))
        if s == "middle":
            order = sorted(pool, key=lambda o: (lat(o.centroid), o.id))
            mid = (
                lat(order[len(order) // 2].centroid)
                if len(order) % 2
                else ((lat(order[len(order) // 2 - 1].centroid) + lat(order[len(order) // 2].centroid)) / 2)
            )
            return [(abs(lat(o.centroid) - mid), o.id) for o in pool], 0.1
        if s in {"worst", "best"}:
            sign = 1.0 if s == "worst" else -1.0

            def q(o: SceneObject) -> float:
                p = o.quality.psnr_db if o.quality.psnr_db is not None else 0.0
                return sign * (p + 10.0 * o.coverage)

            return [(q(o), o.id) for o in pool], 0.5
        if size == "big":
            return [(-math.log(max(_volume(o), 1e-9)), o.id) for o in pool], math.log(1.2)
        if size == "small":
            return [(math.log(max(_volume(o), 1e-9)), o.id) for o in pool], math.log(1.2)
        if size == "tall":
            return [(-o.aabb.size[2], o.id) for o in pool], 0.05
        if size == "short":
            return [(o.aabb.size[2], o.id) for o in pool], 0.05
        if size == "high":
            return [(-o.aabb.max[2], o.id) for o in pool], 0.05
        if size == "low":
            return [(o.aabb.min[2], o.id) for o in pool], 0.05
        return None


_NOT_HEADS = {
    "the", "a", "an", "this", "that", "these", "those", "one", "ones", "thing", "things", "object", "item", "me",
    "you", "your", "my", "our", "left", "right", "side", "from", "with", "which", "please", "there",
    "here", "front", "back", "middle", "center", "centre", "near", "nearest", "closest", "farthest", "furthest",
    "biggest", "smallest", "largest", "tallest", "shortest", "first", "second", "third", "fourth", "fifth",
    "last", "next", "like", "look", "see", "show", "mark", "point", "out", "want", "take", "focus", "highlight",
    "can", "could", "would", "and", "also", "too", "two", "to", "is", "are", "was", "on", "top", "under", "by",
    "other", "others", "another", "else", "same", "either", "neither", "both", "whatever", "whichever",
    "anything", "something", "everything", "stuff",
}  # fmt: skip
_NOT_HEADS |= set(COLOR_WORDS)


def _one_edit(a: str, b: str) -> bool:
    """Whether two strings are at most one insertion, deletion or substitution apart."""
    if a == b:
        return True
    if abs(len(a) - len(b)) > 1:
        return False
    if len(a) > len(b):
        a, b = b, a
    i = 0
    while i < len(a) and a[i] == b[i]:
        i += 1
    return a[i:] == b[i + 1 :] or (len(a) == len(b) and a[i + 1 :] == b[i + 1 :])


def _distance_margin(d: float) -> float:
    """Two distances closer than this are a tie: 10 cm plus 3% of the distance."""
    return 0.1 + 0.03 * d


def _segment_dist(p: Vec3, a: Vec3, b: Vec3) -> tuple[float, float]:
    """Horizontal distance from ``p`` to the segment ab and the projection parameter t."""
    ax, ay = b[0] - a[0], b[1] - a[1]
    n2 = ax * ax + ay * ay
    if n2 < 1e-12:
        return _xy_dist(p, a), 0.5
    t = ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / n2
    tc = min(1.0, max(0.0, t))
    q = (a[0] + tc * ax, a[1] + tc * ay, 0.0)
    return math.hypot(p[0] - q[0], p[1] - q[1]), t
