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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

from rapidfuzz import fuzz, process

from scene_model import SceneModel, SceneObject, Vec3

from ._grounding import GroundedReference
from ._lexicon import ORDINALS, SYNONYMS, singular, singular_phrase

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
    "hello", "today", "weather", "reconstructed", "reconstruction", "poorly", "badly", "blurry", "views",
}  # fmt: skip

_ID_RE = re.compile(r"(?:\b(?:object|item|id|number|no|instance)\s*#?\s*|#\s*)(\d+)\b")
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

    @property
    def single(self) -> int | None:
        return self.ids[0] if len(self.ids) == 1 and not self.ambiguous else None


def _dist(a: Vec3, b: Vec3) -> float:
    return math.dist(a, b)


class LabelIndex:
    """Surface words -> scene labels, built once per Scene Model version."""

    def __init__(self, scene: SceneModel) -> None:
        self.scene = scene
        self.by_label: dict[str, list[SceneObject]] = {}
        self.by_candidate: dict[str, list[SceneObject]] = {}
        for obj in scene.active_objects:
            self.by_label.setdefault(obj.label.lower(), []).append(obj)
            for c in obj.candidate_labels:
                if c.confidence >= 0.25 and c.label.lower() != obj.label.lower():
                    self.by_candidate.setdefault(c.label.lower(), []).append(obj)
        self.surface: dict[str, set[str]] = {}
        for label in set(self.by_label) | set(self.by_candidate):
            self._add(label, label)
            self._add(singular_phrase(label), label)
            forms = {label}
            parts = label.replace("_", " ").split()
            if len(parts) > 1 and len(parts[-1]) >= 3:
                # "office chair" is also a "chair", "dining table" a "table" (the head noun)
                forms.add(parts[-1])
                self._add(" ".join(parts), label)
            for form in forms:
                for canon, syns in SYNONYMS.items():
                    if form == canon or form in syns:
                        for w in (canon, *syns):
                            self._add(w, label)
            if len(parts) > 1 and len(parts[-1]) >= 3:
                self._add(parts[-1], label)
        self.words = sorted(self.surface, key=len, reverse=True)

    def _add(self, word: str, label: str) -> None:
        self.surface.setdefault(word, set()).add(label)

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
                for cand in (" ".join(toks[i : i + n]), " ".join([*toks[i : i + n - 1], sing[i + n - 1]])):
                    if cand in self.surface:
                        return self.surface[cand], cand, i, i + n
        # fuzzy: misspellings of words of 4+ letters
        for i, t in enumerate(sing):
            if len(t) < 5 or t in _STOP or t in _COMMON:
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
            r"\b(?:i am|i m|i'm|we are) (?:pointing|looking|aiming|selecting)(?: at)?\b|\bi (?:point|pointed|selected) (?:at)?\b|"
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
                r"\b(?:that )?(?:i am|i m|i'm|we are) (?:pointing|looking|aiming|selecting)(?: at)?\b", "", p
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
        sup = re.match(r"^(.*?)\b(nearest|closest|farthest|furthest)\s+(.+?)\s+(to|from)\s+(.+)$", p)
        if sup is not None and self.index.match(sup.group(3)) is not None:
            # "the closest chair to the door" -> "the chair closest to the door"
            p = f"{sup.group(1)}{sup.group(3)} {sup.group(2)} {sup.group(4)} {sup.group(5)}"
        rel = _REL_RE.search(p)
        if rel is not None and not p[rel.end() :].strip(" ,?"):
            rel = None  # "the nearest chair": a superlative, not a relation to a second phrase
        head = p[: rel.start()] if rel else p
        hit = self.index.match(head)
        if hit is None and rel is not None:
            hit = self.index.match(p)
            rel = None
            head = p
        if hit is None:
            # "<label> 4" with a bare number: an id
            num = re.search(r"\b(\d+)\b", p)
            if num and self.scene.object(int(num.group(1))) is not None:
                return self._explicit(int(num.group(1)))
            if words and words[0] in {"this", "that", "these", "those", "it"}:
                return self.deixis()
            found = self._semantic(core, want_single)
            if found is not None:
                return found
            return Resolved(ids=[], source="none", unknown_word=core or None)
        labels, _word, _s, e = hit
        toks = head.split()
        after = toks[e:] if e < len(toks) else []
        if after and after[0].isdigit():
            oid = int(after[0])
            obj = self.scene.object(oid)
            if obj is not None:
                return self._explicit(oid)
        cands = self.index.objects(labels)
        label = self._label_of(labels, cands)
        if not cands:
            return Resolved(ids=[], label=label, source="label")
        # deixis with a class word: "this chair" -> the pointed chair when it is one
        first = p.split()[0] if p.split() else ""
        if first in {"this", "that", "these", "those"}:
            d = self.deixis()
            picked = [i for i in d.ids if i in {c.id for c in cands}]
            if picked:
                return Resolved(ids=picked, label=label, source="deixis", point=d.point)
        narrowed = self._modifiers(head, cands, rel, p)
        if isinstance(narrowed, Resolved):
            narrowed.label = label
            return narrowed
        cands = narrowed
        ids = [c.id for c in cands]
        plural = any(t != singular(t) for t in toks[_s:e]) or " all " in f" {p} " or "every" in p
        if plural and not want_single:
            return Resolved(ids=ids, label=label, source="label")
        return Resolved(ids=ids, label=label, source="label", ambiguous=len(ids) > 1 and want_single)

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

    def _label_of(self, labels: set[str], cands: Sequence[SceneObject]) -> str:
        if len(labels) == 1:
            return next(iter(labels))
        counts = {lab: len(self.index.by_label.get(lab, [])) for lab in labels}
        return max(sorted(labels), key=lambda lab: counts[lab])

    def _explicit(self, oid: int) -> Resolved:
        return Resolved(ids=[oid], source="id")

    def _modifiers(
        self, head: str, cands: list[SceneObject], rel: re.Match[str] | None, phrase: str
    ) -> list[SceneObject] | Resolved:
        words = head.split()
        # relation to a second phrase
        if rel is not None:
            relword = rel.group(1)
            tail = phrase[rel.end() :].strip(" ,?")
            if tail in {"me", "us", "here", "you", "the robot", "robot", "the operator", "my position"}:
                here = (
                    self.reference_point if tail in {"you", "the robot", "robot"} else self.operator_position
                )
                sign = -1.0 if relword.startswith(("farthest", "furthest")) else 1.0
                return self._extreme(cands, lambda o: sign * _dist(o.centroid, here))
            other = self.resolve(phrase[rel.end() :], want_single=True)
            if other.single is None and other.point is None:
                if other.ambiguous:
                    return Resolved(
                        ids=[c.id for c in cands],
                        ambiguous=len(cands) > 1,
                        source="label",
                        notes=[f"the reference after '{relword}' is ambiguous"],
                    )
                return cands
            ref_obj = self.scene.object(other.single) if other.single is not None else None
            ref: Vec3 = ref_obj.centroid if ref_obj is not None else other.point  # type: ignore[assignment]
            pool = [c for c in cands if ref_obj is None or c.id != ref_obj.id]
            if not pool:
                return cands
            if relword.startswith(("farthest", "furthest")):
                return self._extreme(pool, lambda o: -_dist(o.centroid, ref))
            if relword in {"on", "on top of"} and ref_obj is not None:
                pool = [c for c in pool if _on(c, ref_obj)] or pool
            elif relword in {"under", "underneath", "below", "beneath"} and ref_obj is not None:
                pool = [c for c in pool if _on(ref_obj, c)] or pool
            elif "left" in relword:
                pool = [c for c in pool if self.viewer.lateral(c.centroid) < self.viewer.lateral(ref)] or pool
            elif "right" in relword:
                pool = [c for c in pool if self.viewer.lateral(c.centroid) > self.viewer.lateral(ref)] or pool
            return self._extreme(pool, lambda o: _dist(o.centroid, ref))
        if (
            any(w in {"middle", "center", "centre", "central"} for w in words)
            and len(cands) % 2 == 1
            and len(cands) >= 3
        ):
            order = sorted(cands, key=lambda o: (self.viewer.lateral(o.centroid), o.id))
            return [order[len(order) // 2]]
        ordinal = next((ORDINALS[w] for w in words if w in ORDINALS), None)
        last = "last" in words
        side = (
            "left"
            if any(w in {"left", "leftmost"} for w in words)
            else ("right" if any(w in {"right", "rightmost"} for w in words) else None)
        )
        if ordinal is not None or last or side is not None:
            if side is None and ("front" in words or "nearest" in words or "closest" in words):
                order = sorted(cands, key=lambda o: (_dist(o.centroid, self.reference_point), o.id))
            else:
                order = sorted(cands, key=lambda o: (self.viewer.lateral(o.centroid), o.id))
                if side == "right":
                    order.reverse()
            k = (ordinal or 1) - 1
            if last:
                k = len(order) - 1 if ordinal is None else len(order) - ordinal
            if 0 <= k < len(order):
                return [order[k]]
            return Resolved(
                ids=[c.id for c in cands],
                ambiguous=True,
                source="label",
                notes=[f"there are only {len(order)}"],
            )
        if any(w in {"nearest", "closest"} for w in words):
            return self._extreme(cands, lambda o: _dist(o.centroid, self.reference_point))
        if any(w in {"farthest", "furthest"} for w in words):
            return self._extreme(cands, lambda o: -_dist(o.centroid, self.reference_point))
        if any(w in {"biggest", "largest", "big", "large", "bigger", "larger"} for w in words):
            return self._extreme(cands, lambda o: -_volume(o))
        if any(w in {"smallest", "small", "little", "tiny", "smaller"} for w in words):
            return self._extreme(cands, _volume)
        if any(w in {"tallest", "highest", "tall", "taller", "higher"} for w in words):
            return self._extreme(cands, lambda o: -o.aabb.max[2])
        if any(w in {"lowest", "shortest", "shorter", "lower"} for w in words):
            return self._extreme(cands, lambda o: o.aabb.max[2])
        return cands

    @staticmethod
    def _extreme(pool: list[SceneObject], key: object) -> list[SceneObject]:
        f = key  # a callable SceneObject -> float
        scored = sorted(((f(o), o.id, o) for o in pool), key=lambda t: (t[0], t[1]))  # type: ignore[operator]
        if len(scored) >= 2 and abs(scored[0][0] - scored[1][0]) < 1e-6:
            return [scored[0][2], scored[1][2]]
        return [scored[0][2]]


def _volume(o: SceneObject) -> float:
    s = o.aabb.size
    return s[0] * s[1] * s[2]


def _on(top: SceneObject, base: SceneObject) -> bool:
    """``top`` rests on ``base``: its bottom is near the base's top and their footprints overlap."""
    ta, ba = top.aabb, base.aabb
    overlap = (
        ta.min[0] < ba.max[0] and ta.max[0] > ba.min[0] and ta.min[1] < ba.max[1] and ta.max[1] > ba.min[1]
    )
    return overlap and abs(ta.min[2] - ba.max[2]) < 0.15 and top.centroid[2] > base.centroid[2]
