"""Entity linking: noun phrases -> object ids of the live Scene Model.

A phrase resolves through, in order: an explicit id ("object 12", "#12", "table 4"), deixis ("this",
"that one", "it": the ray / selection / history), a class word (labels, candidate labels, synonyms,
fuzzy spelling) narrowed by modifiers: ordinals with a direction ("the second chair from the left"),
extremes ("the leftmost", "the biggest", "the closest"), and relations to a second phrase ("the table
nearest the door", "the chair next to the sofa"). Several equally good candidates are reported as
ambiguous, never silently picked.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from rapidfuzz import fuzz, process

from scene_model import SceneModel, SceneObject, Vec3

from ._grounding import GroundedReference
from ._lexicon import HYPERNYMS, SYNONYMS, singular, singular_phrase
from ._referents import Referent
from ._referring import Candidate, ReferringResolver, ReferringResult

DEICTIC = {"this", "that", "it", "these", "those", "them", "here", "there", "this one", "that one"}
_STOP = {
    "the", "a", "an", "some", "any", "all", "my", "our", "your", "of", "please", "object", "objects",
    "thing", "things", "item", "items", "one", "ones", "every", "each",
}  # fmt: skip

# ordinary words that must never be read as a misspelt class name ("tell" is not "telly")
_COMMON = {
    "there", "where", "which", "what", "these", "those", "their", "about", "above", "below", "under", "after",
    "again", "along", "around", "behind", "beside", "between", "close", "closer", "closest", "nearest", "front",
    "right", "left", "leftmost", "rightmost", "middle", "first", "second", "third", "last", "biggest", "smallest",
    "going", "moving", "drive", "navigate", "inspect", "approach", "patrol", "highlight", "remember", "forget",
    "describe", "distance", "quality", "coverage", "status", "mission", "robot", "please", "could", "would",
    "should", "tell", "show", "shows", "looks", "look", "color", "colour", "still", "state", "place", "spot",
    "point", "position", "location", "scene", "room", "everything", "anything", "something", "nothing", "thanks",
    "hello", "today", "weather", "plan", "plans", "reconstructed", "reconstruction", "poorly", "badly", "blurry", "views",
    "continue", "contain", "contains", "alright", "resume",
}  # fmt: skip

_ID_RE = re.compile(r"(?:\b(?:object|item|id|number|no|instance)\s*#?\s*|#\s*)(\d+)\b")
# a number with a unit is a quantity, never an object id: "go straight for 1 metre", "back up 50 cm"
_QUANTITY_UNIT = (
    r"\s*(?:m|cm|mm|meters?|metres?|centimet(?:er|re)s?|millimet(?:er|re)s?|feet|foot|ft|inch(?:es)?|yards?|"
    r"degrees?|deg|%|percent|db|decibels?|seconds?|secs?|minutes?|mins?|times|steps?)\b"
)
_BARE_ID_RE = re.compile(rf"(?<![\d.])(\d+)(?![\d.])(?!{_QUANTITY_UNIT})")
_REL_RE = re.compile(
    r"\b(nearest(?: to)?|closest(?: to)?|next to|near(?: to)?|close to|beside|by|farthest from|furthest from|"
    r"on top of|on|under|underneath|below|beneath|left of|to the left of|right of|to the right of|in front of|behind)\b"
)


@dataclass
class Viewer:
    """Whose left and right: a position and a heading (yaw) in the map frame."""

    position: Vec3
    yaw: float

    def right_axis(self) -> tuple[float, float]:
        return (math.sin(self.yaw), -math.cos(self.yaw))

    def lateral(self, p: Vec3) -> float:
        """Signed offset to the viewer's right (metres)."""
        rx, ry = self.right_axis()
        return (p[0] - self.position[0]) * rx + (p[1] - self.position[1]) * ry


@dataclass
class Resolved:
    """What a phrase linked to."""

    ids: list[int]
    label: str | None = None
    source: Literal["id", "deixis", "label", "history", "none"] = "none"
    ambiguous: bool = False
    point: Vec3 | None = None
    unknown_word: str | None = None
    notes: list[str] = field(default_factory=list)
    missing: str | None = None  # what the expression asked for that the map does not have ("a red chair")
    candidates: list[Candidate] = field(default_factory=list)  # the resolver's ranking with predicate scores

    @property
    def single(self) -> int | None:
        return self.ids[0] if len(self.ids) == 1 and not self.ambiguous else None


def _dist(a: Vec3, b: Vec3) -> float:
    return math.dist(a, b)


_TIERS = ("exact", "synonym", "head", "hypernym", "related", "candidate")
# head nouns of multi-word labels that are ordinary words, never read as the class ("can" of "trash can")
_WEAK_HEADS = {"can", "unit", "stand", "set", "bin", "case", "top", "area", "light"}


class LabelIndex:
    """Surface words -> scene labels, built once per Scene Model version.

    Every word has a tier: ``exact`` (the label itself, its plural, without spaces), ``synonym``
    (another word for the same class), ``head`` (the head noun of a multi-word label: "table" for
    "side table"), ``hypernym`` (a category: "furniture", "seat"), ``related`` (a kind of a class the
    scene has: "desk" means the tables when there is no desk), ``candidate`` (a label only among the
    objects' candidate labels). A word resolves to its best tier only: "chair" means the chairs when
    the scene has chairs, and the armchairs or office chairs only when it has none.
    """

    def __init__(self, scene: SceneModel) -> None:
        self.scene = scene
        self.by_label: dict[str, list[SceneObject]] = {}
        self.by_candidate: dict[str, list[SceneObject]] = {}
        for obj in scene.active_objects:
            self.by_label.setdefault(obj.label.lower(), []).append(obj)
            for c in obj.candidate_labels:
                if c.confidence >= 0.25 and c.label.lower() != obj.label.lower():
                    self.by_candidate.setdefault(c.label.lower(), []).append(obj)
        self._tiers: dict[str, dict[str, set[str]]] = {}
        for label in self.by_label:
            self._forms(label, "exact", "synonym", "head")
        present = set(self.by_label)
        for cat, members in HYPERNYMS.items():
            for m in members:
                for lab in present:
                    if lab == m or singular_phrase(lab) == m:
                        self._add(cat, lab, "hypernym")
            # a kind of a class the scene has: "desk" -> the tables when there is no desk
            if cat in present:
                for m in members:
                    self._add(m, cat, "related")
        for label in self.by_candidate:
            if label not in self.by_label:
                self._forms(label, "candidate", "candidate", "candidate")
        self.surface: dict[str, set[str]] = {}
        self.tier: dict[str, str] = {}
        for word, tiers in self._tiers.items():
            best = next(t for t in _TIERS if t in tiers)
            self.surface[word] = tiers[best]
            self.tier[word] = best
        self.words = sorted(self.surface, key=len, reverse=True)

    def _forms(self, label: str, exact: str, syn: str, head: str) -> None:
        norm = label.replace("_", " ")
        for form in {label, norm, singular_phrase(norm), norm.replace(" ", "")}:
            self._add(form, label, exact)
        canon_forms = {norm, singular_phrase(norm)}
        for canon, syns in SYNONYMS.items():
            if canon in canon_forms:
                for w in syns:
                    self._add(w, label, syn)
                    self._add(w.replace(" ", ""), label, syn)
            elif canon_forms & set(syns):
                self._add(canon, label, syn)
        parts = norm.split()
        if len(parts) > 1 and len(parts[-1]) >= 3 and parts[-1] not in _WEAK_HEADS:
            self._add(parts[-1], label, head)

    def _add(self, word: str, label: str, tier: str) -> None:
        self._tiers.setdefault(word, {}).setdefault(tier, set()).add(label)

    def tier_of(self, word: str) -> str:
        return self.tier.get(word, "exact")

    def objects(self, labels: set[str]) -> list[SceneObject]:
        out: dict[int, SceneObject] = {}
        for lab in labels:
            for o in self.by_label.get(lab, []):
                out[o.id] = o
        if not out:
            for lab in labels:
                for o in self.by_candidate.get(lab, []):
                    out[o.id] = o
        return sorted(out.values(), key=lambda o: o.id)

    def match(self, phrase: str) -> tuple[set[str], str, int, int] | None:
        """The longest class word in ``phrase``: (scene labels, the word, start, end) or None."""
        toks = phrase.split()
        sing = [singular(t) for t in toks]
        for n in (3, 2, 1):
            for i in range(len(toks) - n + 1):
                span = toks[i : i + n]
                forms = [" ".join(span), " ".join([*span[:-1], sing[i + n - 1]])]
                if n > 1:  # "arm chair" for "armchair", "trash can" for "trashcan"
                    forms += ["".join(span), "".join([*span[:-1], sing[i + n - 1]])]
                for cand in forms:
                    if cand in self.surface:
                        return self.surface[cand], cand, i, i + n
        # fuzzy: misspellings of words of 4+ letters
        for i, t in enumerate(sing):
            if len(t) == 4 and t not in _STOP and t not in _COMMON and t.isalpha():
                # a dropped letter of a short word: "char" -> "chair" (one insertion, nothing else)
                near = [w for w in self.words if len(w) == 5 and " " not in w and _one_insertion(t, w)]
                if len(near) == 1:
                    return self.surface[near[0]], near[0], i, i + 1
            if len(t) < 4 or t in _STOP or t in _COMMON:
                continue
            swapped = [t[:k] + t[k + 1] + t[k] + t[k + 2 :] for k in range(len(t) - 1)]
            hit_sw = next((w for w in swapped if w in self.surface), None)
            if hit_sw is not None:  # two letters swapped: "chiar" -> "chair"
                return self.surface[hit_sw], hit_sw, i, i + 1
            if len(t) < 5:
                continue
            got = process.extractOne(t, self.words, scorer=fuzz.ratio, score_cutoff=86 if len(t) < 7 else 82)
            if got is not None and abs(len(got[0]) - len(t)) <= 2:
                return self.surface[got[0]], got[0], i, i + 1
        return None


class Linker:
    """Resolves noun phrases against one Scene Model, a viewer and the grounding / history."""

    def __init__(
        self,
        scene: SceneModel,
        *,
        index: LabelIndex | None = None,
        grounded: GroundedReference | None = None,
        history_ids: Sequence[int] = (),
        viewer: Viewer | None = None,
        semantic: Callable[[str], Sequence[tuple[int, float]]] | None = None,
        operator_position: Vec3 | None = None,
        history_group: Sequence[int] = (),
        places: Mapping[str, Vec3] | None = None,
    ) -> None:
        self.scene = scene
        self.index = index if index is not None else LabelIndex(scene)
        self.grounded = grounded if grounded is not None else GroundedReference(source="none")
        self.history_ids = [i for i in history_ids if self._active(i)]
        self.history_group = [i for i in history_group if self._active(i)]  # "them": the last turn's objects
        self.viewer = viewer if viewer is not None else self._default_viewer()
        self.semantic = semantic  # free-text search (the tools' find_objects: synonyms, embeddings)
        # where "me" is: the headset's reported position, else the viewer (ray origin / robot)
        self.operator_position = operator_position if operator_position is not None else self.viewer.position
        self.places: dict[str, Vec3] = dict(places or {})
        # every noun phrase the referring resolver answered, in order (the LLM path's referent check)
        self.referents: list[Referent] = []
        self.referring = ReferringResolver(
            self.index,
            self.viewer,
            places=self.places,
            operator_position=self.operator_position,
            robot_position=self.reference_point,
        )
        self.referring.group = self.history_group

    def _default_viewer(self) -> Viewer:
        if self.scene.robot is not None:
            return Viewer(self.scene.robot.position, self.scene.robot.yaw)
        lo = self.scene.bounds.aabb.min
        c = self.scene.bounds.aabb.center
        return Viewer((c[0], lo[1], 0.0), math.pi / 2)  # standing at the near wall, looking +y

    def _active(self, oid: int) -> bool:
        o = self.scene.object(oid)
        return o is not None and o.status.value == "active"

    @property
    def reference_point(self) -> Vec3:
        """Where 'closest' is measured from when no reference is named (the robot, else the viewer)."""
        if self.scene.robot is not None:
            return self.scene.robot.position
        return self.viewer.position

    # -- deixis --------------------------------------------------------------------------------
    def deixis(self) -> Resolved:
        g = self.grounded
        if g.object_ids:
            return Resolved(ids=list(g.object_ids), source="deixis", point=g.point)
        if g.point is not None:
            return Resolved(ids=[], source="deixis", point=g.point)
        if self.history_ids:
            return Resolved(ids=[self.history_ids[-1]], source="history")
        return Resolved(ids=[], source="none")

    # -- phrases -------------------------------------------------------------------------------
    def resolve(self, phrase: str, *, want_single: bool = True) -> Resolved:
        p = phrase.strip()
        m = _ID_RE.search(p)
        if m:
            return self._explicit(int(m.group(1)))
        if re.search(
            r"\b(?:i am|i m|i'm|we are|am i|are we) (?:pointing|looking|aiming|selecting)(?: at)?\b|\bi (?:point|pointed|selected) (?:at)?\b|"
            r"\b(?:under|in) (?:the|my) (?:ray|pointer|cursor)\b|\bthe (?:selected|pointed|highlighted) (?:one|object|thing)\b",
            p,
        ):
            d = self.deixis()
            hit_pt = self.index.match(p)
            if hit_pt is None:
                return d
            keep = [i for i in d.ids if i in {o.id for o in self.index.objects(hit_pt[0])}]
            if keep:
                return Resolved(ids=keep, source="deixis", point=d.point)
            # the pointed thing is not of the named class: resolve the class words alone
            p = re.sub(
                r"\b(?:that )?(?:i am|i m|i'm|we are|am i|are we) (?:pointing|looking|aiming|selecting)(?: at)?\b",
                "",
                p,
            ).strip()
        if re.fullmatch(
            r"(?:all of |each of |both of )?(?:them|those|these|they|those ones|these ones|all of those)", p
        ):
            g = self.grounded
            if len(g.object_ids) > 1:
                return Resolved(ids=list(g.object_ids), source="deixis")
            if self.history_group:
                return Resolved(ids=list(self.history_group), source="history")
        words = [w for w in p.split() if w not in _STOP]
        core = " ".join(words)
        if (
            not core
            or core in DEICTIC
            or (
                len(words) <= 2
                and words[0] in {"this", "that", "it", "there", "here"}
                and self.index.match(core) is None
            )
        ):
            return self.deixis()
        hit = self.index.match(p)
        if hit is not None:
            toks = p.split()
            e = hit[3]
            if (
                e < len(toks)
                and toks[e].isdigit()
                and self.scene.object(int(toks[e])) is not None
                and re.match(_QUANTITY_UNIT, " " + " ".join(toks[e + 1 : e + 2])) is None
            ):
                return self._explicit(int(toks[e]))  # "chair 4"
            labels = hit[0]
            cands = self.index.objects(labels)
            first = toks[0] if toks else ""
            if first in {"this", "that", "these", "those"} and cands:
                # deixis with a class word: "this chair" -> the pointed chair when it is one
                d = self.deixis()
                picked = [i for i in d.ids if i in {c.id for c in cands}]
                if picked:
                    return Resolved(ids=picked, label=self.label_of(labels), source="deixis", point=d.point)
        # a pronoun head ("the one by the window", "anything on the table") only without deixis or a number
        relative = re.sub(r"\b(?:that|which) (?=is|are|was|were|has|have|looks|sits|stands|lies)\b", " ", p)
        pronoun_ok = hit is not None or not (
            re.search(r"\b\d+\b", p)
            or any(w in {"this", "that", "it", "these", "those", "there", "here"} for w in relative.split())
        )
        ref = self.referring.resolve(p) if pronoun_ok else None
        if ref is not None and ref.status != "no_head":
            self.referents.append(Referent(p, ref))
            return _from_referring(ref, want_single, p)
        if ref is not None and ref.parsed is not None and ref.parsed.head in {"one", "ones"}:
            # "the one by the sofa" with no earlier objects: a pronoun with nothing to stand for (before,
            # the sofa itself, or the leftmost object of the map for "the one on the left")
            return Resolved(ids=[], source="none")
        if hit is not None:  # "any damage on the door": the class word alone
            word = " ".join(p.split()[hit[2] : hit[3]])
            ref = self.referring.resolve(word)
            if ref.status != "no_head":
                self.referents.append(Referent(word, ref))
            return _from_referring(ref, want_single, p)
        # no class word: "<label> 4" with a bare number is an id
        num = _BARE_ID_RE.search(p)
        if num and self.scene.object(int(num.group(1))) is not None:
            return self._explicit(int(num.group(1)))
        if words and words[0] in {"this", "that", "these", "those", "it"}:
            return self.deixis()
        found = self._semantic(core, want_single)
        if found is not None:
            return found
        return Resolved(ids=[], source="none", unknown_word=core or None)

    def _semantic(self, core: str, want_single: bool) -> Resolved | None:
        """Objects the free-text search ranks best for an unknown phrase (ties stay ambiguous)."""
        content = [w for w in core.split() if len(w) >= 3 and w not in _COMMON]
        if self.semantic is None or not content:
            return None
        hits = [(i, sc) for i, sc in self.semantic(core) if sc >= 0.5 and self._active(i)]
        if not hits:
            return None
        top = max(sc for _i, sc in hits)
        best = sorted({i for i, sc in hits if sc >= top - 0.02})
        return Resolved(
            ids=best, source="label", ambiguous=len(best) > 1 and want_single, notes=["semantic search"]
        )

    def label_of(self, labels: set[str]) -> str:
        """The one label to name a phrase that matched ``labels`` (an index hit's label set): the
        label itself when there is one, else the one with the most objects (ties: alphabetical)."""
        if len(labels) == 1:
            return next(iter(labels))
        counts = {lab: len(self.index.by_label.get(lab, [])) for lab in labels}
        return max(sorted(labels), key=lambda lab: counts[lab])

    def _explicit(self, oid: int) -> Resolved:
        return Resolved(ids=[oid], source="id")


def _one_insertion(short: str, long: str) -> bool:
    """``long`` is ``short`` with one letter inserted."""
    return any(long[:k] + long[k + 1 :] == short for k in range(len(long)))


def _from_referring(ref: ReferringResult, want_single: bool, phrase: str) -> Resolved:
    """The resolver's ranked result as a link: one id, the tied candidates (ambiguous), or nothing."""
    notes = [*ref.notes]
    if ref.status == "unique" and ref.best is not None:
        return Resolved(
            ids=[ref.best], label=ref.label, source="label", notes=notes, candidates=ref.candidates
        )
    if ref.status == "none":
        return Resolved(ids=[], label=ref.label, source="label", missing=ref.missing, notes=notes)
    plural = ref.parsed.plural or " all " in f" {phrase} " or "every" in phrase.split()
    ids = ref.tied or [c.id for c in ref.candidates]
    if plural and not want_single:
        return Resolved(ids=ids, label=ref.label, source="label", notes=notes, candidates=ref.candidates)
    return Resolved(
        ids=ids,
        label=ref.label,
        source="label",
        ambiguous=len(ids) > 1 and want_single,
        notes=notes,
        candidates=ref.candidates,
    )


def _on(top: SceneObject, base: SceneObject) -> bool:
    """``top`` rests on ``base``: its bottom is near the base's top and their footprints overlap."""
    ta, ba = top.aabb, base.aabb
    overlap = (
        ta.min[0] < ba.max[0] and ta.max[0] > ba.min[0] and ta.min[1] < ba.max[1] and ta.max[1] > ba.min[1]
    )
    return overlap and abs(ta.min[2] - ba.max[2]) < 0.15 and top.centroid[2] > base.centroid[2]
