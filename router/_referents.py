"""The post-validator's referent check: an object id an LLM chose for a referring expression is checked
against the deterministic resolver's answer for the same expression.

The rules parse of the utterance records every noun phrase it resolved (``Linker.referents``: the phrase
and the ``ReferringResult``). For each object id of the model's decision, the phrase whose class holds
that object (else, when the decision names one object and the utterance one class phrase, that phrase)
is its referent:

- ``unique`` and the model chose another object: the id is repaired to the resolver's, reported;
- ``ambiguous`` (the leading candidates within the margin): a clarification listing them, unless the
  field is a list and the phrase is plural ("the chairs");
- ``none`` (nothing matches, "the green chair" in a map without one): a clarification naming it.

Ids the utterance gives explicitly ("object 12"), deixis ("this one") and history ("it") record no
referent and pass unchanged; so does an id of a class the utterance never named when the decision
names several objects (the model may have had a reason the rules cannot see).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from scene_model import SceneModel

from ._decisions import ClarifyDecision, ClarifyReason, Decision, MissionDecision, ToolCallDecision
from ._inputs import ValidationIssue
from ._referring import ReferringResult

ID_FIELDS = ("object_id", "target_id", "second_id")
ID_LIST_FIELDS = ("object_ids", "target_ids")


@dataclass(frozen=True)
class Referent:
    """One noun phrase of the utterance and what the resolver made of it."""

    phrase: str
    result: ReferringResult


@dataclass
class ReferentCheck:
    """The outcome: the (possibly repaired) arguments, the repairs made, or a clarification."""

    arguments: dict[str, Any]
    repairs: list[ValidationIssue]
    clarify: ClarifyDecision | None = None
    issue: ValidationIssue | None = None


def decision_arguments(decision: Decision) -> dict[str, Any] | None:
    """The id-carrying arguments of a tool call or a mission (a mission's are its ``target_ids``)."""
    if isinstance(decision, ToolCallDecision):
        return dict(decision.arguments)
    if isinstance(decision, MissionDecision):
        return {"target_ids": list(decision.arguments.target_ids)}
    return None


def _ids_in(args: dict[str, Any]) -> list[tuple[str, int, bool]]:
    """(field, id, in a list) for every object id of the arguments."""
    out: list[tuple[str, int, bool]] = []
    for key in ID_FIELDS:
        v = args.get(key)
        if isinstance(v, int) and not isinstance(v, bool):
            out.append((key, v, False))
    for key in ID_LIST_FIELDS:
        v = args.get(key)
        if isinstance(v, list):
            out.extend((f"{key}.{i}", x, True) for i, x in enumerate(v) if isinstance(x, int))
    return out


def _names(ids: list[int]) -> str:
    s = [str(i) for i in ids]
    return s[0] if len(s) == 1 else ", ".join(s[:-1]) + " or " + s[-1]


def _why(result: ReferringResult) -> str:
    best = result.candidates[0]
    preds = ", ".join(f"{k} {v:.2f}" for k, v in best.predicates.items() if k != "label")
    return f" ({preds})" if preds else ""


def _referent_for(
    oid: int, scene: SceneModel, referents: list[Referent], used: set[int], n_ids: int
) -> int | None:
    """The index of the phrase that refers to ``oid``: one whose class holds the object, else the only
    class phrase when the decision names one object."""
    obj = scene.object(oid)
    label = obj.label if obj is not None else None
    for k, r in enumerate(referents):
        if k in used:
            continue
        p = r.result.parsed
        if label is not None and (label in p.labels or p.tier == "any"):
            return k
        if any(c.id == oid for c in r.result.candidates):
            return k
    free = [k for k in range(len(referents)) if k not in used]
    if n_ids == 1 and len(free) == 1:
        return free[0]
    return None


def check_referents(decision: Decision, scene: SceneModel, referents: list[Referent]) -> ReferentCheck:
    """Check (and repair, or turn into a clarification) the object ids of a model's decision."""
    args = decision_arguments(decision)
    if args is None:
        return ReferentCheck(arguments={}, repairs=[])
    refs = [r for r in referents if r.result.status != "no_head"]
    found = _ids_in(args)
    if not refs or not found:
        return ReferentCheck(arguments=args, repairs=[])
    repairs: list[ValidationIssue] = []
    used: set[int] = set()
    for fld, oid, in_list in found:
        k = _referent_for(oid, scene, refs, used, len(found))
        if k is None:
            continue
        used.add(k)
        ref = refs[k]
        res = ref.result
        if res.status == "none":
            issue = ValidationIssue(
                field=fld, reason=f"{ref.phrase!r} matches nothing in the map", repaired=False
            )
            what = res.missing or ref.phrase
            q = f"I don't see {what} in the map (object {oid} is a {_label(scene, oid)})."
            return _ask(args, repairs, q, ClarifyReason.UNKNOWN_TARGET, [], issue)
        if res.status == "ambiguous":
            tied = res.tied or [c.id for c in res.candidates]
            if in_list and (res.parsed.plural or len(found) > 1) and oid in tied:
                continue  # "the chairs": any of them
            issue = ValidationIssue(
                field=fld, reason=f"{ref.phrase!r} fits objects {_names(tied)} equally well", repaired=False
            )
            q = f"Which {res.label or 'object'} do you mean: {_names(tied)}?"
            return _ask(args, repairs, q, ClarifyReason.AMBIGUOUS_TARGET, tied, issue)
        best = res.best
        if best is None or best == oid:
            continue
        repairs.append(
            ValidationIssue(
                field=fld,
                reason=f"{ref.phrase!r} is object {best}{_why(res)}, not {oid}",
                repaired=True,
            )
        )
        _set(args, fld, best)
    return ReferentCheck(arguments=args, repairs=repairs)


def _label(scene: SceneModel, oid: int) -> str:
    o = scene.object(oid)
    return o.label if o is not None else "unknown object"


def _set(args: dict[str, Any], fld: str, value: int) -> None:
    if "." in fld:
        key, i = fld.split(".")
        lst = list(args[key])
        lst[int(i)] = value
        args[key] = list(dict.fromkeys(lst))
    else:
        args[fld] = value


def _ask(
    args: dict[str, Any],
    repairs: list[ValidationIssue],
    question: str,
    reason: ClarifyReason,
    candidates: list[int],
    issue: ValidationIssue,
) -> ReferentCheck:
    return ReferentCheck(
        arguments=args,
        repairs=repairs,
        clarify=ClarifyDecision(question=question, reason=reason, candidates=list(dict.fromkeys(candidates))),
        issue=issue,
    )
