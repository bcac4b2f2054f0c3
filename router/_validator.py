"""The post-validator: nothing a router proposes is executed before it passes here.

Checks, in order: the tool exists; deterministic repairs (ids given as strings, a 2-D point gets the
floor height, a point given as a dict, a standoff outside the robot's limits is clamped, a label in
the wrong case, missing required mode); argument completeness and types (jsonschema against the tools'
generated input schemas, then the tools' own argument model); object existence and merge resolution
(a stale id becomes its survivor, reported; a removed / split / unknown id becomes a clarification);
state consistency (no reinspect of an object that is not in the map, no cancel of an unknown mission);
and the pre-router's policy bounds. On the LLM path, the model's object ids are checked against the
referring-expression resolver's reading of the utterance first (``_referents.check_referents``): a
different object for a unique expression is repaired, an ambiguous or unmatched one asked. Every repair is reported; anything else becomes a clarification.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any

import jsonschema
from pydantic import ValidationError

from scene_model import ObjectStatus, SceneModel
from tools import SafetyConfig, ToolError, tool_schemas, validate_arguments

from ._decisions import (
    ClarifyDecision,
    ClarifyReason,
    Decision,
    MissionDecision,
    ToolCallDecision,
)
from ._inputs import ValidationIssue, ValidationReport
from ._prerouter import policy_check
from ._referents import ID_FIELDS as _ID_FIELDS
from ._referents import ID_LIST_FIELDS as _ID_LIST_FIELDS
from ._referents import Referent, check_referents


@lru_cache(maxsize=1)
def _schemas() -> dict[str, dict[str, Any]]:
    return {name: d["input_schema"] for name, d in tool_schemas().items()}


@lru_cache(maxsize=64)
def _validator(name: str) -> jsonschema.protocols.Validator:
    schema = _schemas()[name]
    cls = jsonschema.validators.validator_for(schema)
    return cls(schema)


def tool_names() -> list[str]:
    return list(_schemas())


Resolver = Callable[[int, int], tuple[str, int | None, tuple[int, ...]]]
"""(object_id, at_version) -> (status, resolved_id, candidates): the store's causal resolution."""


def scene_resolver(scene: SceneModel) -> Resolver:
    """Causal resolution from the snapshot's own cumulative merge / split lineage (no store round trip)."""
    merges = {m.absorbed_id: m.survivor_id for m in scene.merges}
    splits = {s.source_id: s.result_ids for s in scene.splits}
    by_id = {o.id: o for o in scene.objects}

    def resolve(oid: int, _at: int) -> tuple[str, int | None, tuple[int, ...]]:
        seen = {oid}
        cur = oid
        while True:
            obj = by_id.get(cur)
            if obj is not None and obj.status is ObjectStatus.ACTIVE:
                return "resolved", cur, ()
            if cur in merges and merges[cur] not in seen:
                cur = merges[cur]
                seen.add(cur)
                continue
            if cur in splits:
                return "ambiguous", None, tuple(splits[cur])
            if obj is None:
                return "unknown", None, ()
            return "dangling", None, ()

    return resolve


class PostValidator:
    """Validates and deterministically repairs one decision against one Scene Model."""

    def __init__(self, safety: SafetyConfig | None = None) -> None:
        self.safety = safety if safety is not None else SafetyConfig()

    def validate(
        self,
        decision: Decision,
        scene: SceneModel,
        *,
        resolver: Resolver | None = None,
        reference_version: int | None = None,
        mission_ids: set[str] | None = None,
        mission_active: bool | None = None,
        referents: list[Referent] | None = None,
    ) -> tuple[Decision, ValidationReport]:
        """``referents``: the utterance's noun phrases as the resolver resolved them (the LLM path
        passes them: a model's object id is checked against the resolver's, ``router._referents``)."""
        resolve = resolver if resolver is not None else scene_resolver(scene)
        ref_v = reference_version if reference_version is not None else scene.version
        repairs: list[ValidationIssue] = []
        args: dict[str, Any]
        if isinstance(decision, MissionDecision):
            name, args = (
                "start_mission",
                {"mission": decision.name, "target_ids": list(decision.arguments.target_ids)},
            )
        elif isinstance(decision, ToolCallDecision):
            name, args = decision.name, dict(decision.arguments)
        else:
            return decision, ValidationReport(checked=True)
        if name not in _schemas():
            return self._clarify(
                decision,
                f"I don't have a tool called {name!r}.",
                ClarifyReason.INVALID_ARGUMENTS,
                [ValidationIssue(field="name", reason=f"unknown tool {name!r}", repaired=False)],
                repairs,
            )
        args = self._repair_types(name, args, scene, repairs)
        if referents:
            checked = check_referents(_with_args(decision, name, args), scene, referents)
            repairs.extend(checked.repairs)
            if checked.clarify is not None:
                assert checked.issue is not None
                return checked.clarify, ValidationReport(
                    ok=False, checked=True, repairs=tuple(repairs), issues=(checked.issue,), original=decision
                )
            args = {**args, **checked.arguments}
        # object existence + merge resolution
        issues: list[ValidationIssue] = []
        cands: list[int] = []
        for key in _ID_FIELDS:
            if isinstance(args.get(key), int):
                new, why, c = self._resolve_id(args[key], ref_v, resolve)
                if new is None:
                    issues.append(ValidationIssue(field=key, reason=why, repaired=False))
                    cands.extend(c)
                elif new != args[key]:
                    repairs.append(
                        ValidationIssue(
                            field=key, reason=f"object {args[key]} was merged into {new}", repaired=True
                        )
                    )
                    args[key] = new
        for key in _ID_LIST_FIELDS:
            if isinstance(args.get(key), list):
                out: list[int] = []
                for i, v in enumerate(args[key]):
                    if not isinstance(v, int):
                        continue
                    new, why, c = self._resolve_id(v, ref_v, resolve)
                    if new is None:
                        issues.append(ValidationIssue(field=f"{key}.{i}", reason=why, repaired=False))
                        cands.extend(c)
                        continue
                    if new != v:
                        repairs.append(
                            ValidationIssue(
                                field=f"{key}.{i}", reason=f"object {v} was merged into {new}", repaired=True
                            )
                        )
                    if new not in out:
                        out.append(new)
                args[key] = out
        if issues:
            q = issues[0].reason
            reason = (
                ClarifyReason.STALE_TARGET
                if "no longer" in q or "split" in q
                else ClarifyReason.UNKNOWN_TARGET
            )
            return self._clarify(decision, q + " Which object do you mean?", reason, issues, repairs, cands)
        # state consistency
        if name == "cancel_mission" and args.get("mission_id") is not None and mission_ids is not None:
            if args["mission_id"] not in mission_ids:
                return self._clarify(
                    decision,
                    f"There is no mission {args['mission_id']!r}. Stop everything instead?",
                    ClarifyReason.INVALID_ARGUMENTS,
                    [ValidationIssue(field="mission_id", reason="unknown mission", repaired=False)],
                    repairs,
                )
        if name == "mission_status" and mission_active is False and args.get("mission_id") is None:
            pass  # a status question without a mission is answered by the tool ("no mission")
        # schema + the tools' own model
        errs = sorted(_validator(name).iter_errors(args), key=lambda e: list(e.absolute_path))
        if errs:
            found = [
                ValidationIssue(
                    field=".".join(str(p) for p in e.absolute_path) or "arguments",
                    reason=e.message,
                    repaired=False,
                )
                for e in errs
            ]
            return self._clarify(
                decision,
                _question(name, found[0]),
                ClarifyReason.INVALID_ARGUMENTS if args else ClarifyReason.MISSING_ARGUMENT,
                found,
                repairs,
            )
        try:
            validate_arguments(name, args)
        except ToolError as exc:
            issue = ValidationIssue(field=exc.field or "arguments", reason=exc.reason, repaired=False)
            return self._clarify(
                decision, _question(name, issue), ClarifyReason.INVALID_ARGUMENTS, [issue], repairs
            )
        # rebuild the decision from the repaired arguments
        if isinstance(decision, MissionDecision):
            new_decision: Decision = MissionDecision(
                name=decision.name, arguments={"target_ids": args["target_ids"]}
            )  # type: ignore[arg-type]
        else:
            new_decision = ToolCallDecision(name=name, arguments=args)
        refuse = policy_check(new_decision, scene, self.safety)
        if refuse is not None:
            return refuse, ValidationReport(
                ok=False,
                checked=True,
                repairs=tuple(repairs),
                issues=(ValidationIssue(field="goal", reason=refuse.reason, repaired=False),),
                original=decision,
            )
        changed = new_decision != decision
        return new_decision, ValidationReport(
            ok=True, checked=True, repairs=tuple(repairs), original=decision if changed else None
        )

    # -- pieces ----------------------------------------------------------------------------------
    def _resolve_id(self, oid: int, ref_v: int, resolve: Resolver) -> tuple[int | None, str, tuple[int, ...]]:
        status, rid, cands = resolve(oid, ref_v)
        if status == "resolved" and rid is not None:
            return rid, "", ()
        if status == "ambiguous":
            return None, f"Object {oid} was split into {', '.join(map(str, cands))}.", cands
        if status == "dangling":
            return None, f"Object {oid} is no longer in the map.", ()
        return None, f"There is no object {oid} in the map.", ()

    def _repair_types(
        self, name: str, args: dict[str, Any], scene: SceneModel, repairs: list[ValidationIssue]
    ) -> dict[str, Any]:
        out = dict(args)
        for key in (*_ID_FIELDS, "memory_id", "limit", "offset"):
            v = out.get(key)
            if isinstance(v, str) and v.strip().lstrip("#").isdigit():
                out[key] = int(v.strip().lstrip("#"))
                repairs.append(ValidationIssue(field=key, reason=f"id {v!r} given as text", repaired=True))
            elif isinstance(v, float) and v.is_integer():
                out[key] = int(v)
                repairs.append(ValidationIssue(field=key, reason=f"{v} given as a float", repaired=True))
        for key in _ID_LIST_FIELDS:
            v = out.get(key)
            if isinstance(v, int):
                out[key] = [v]
                repairs.append(
                    ValidationIssue(field=key, reason="a single id given for a list", repaired=True)
                )
            elif isinstance(v, list):
                fixed = []
                for x in v:
                    if isinstance(x, str) and x.strip().lstrip("#").isdigit():
                        fixed.append(int(x.strip().lstrip("#")))
                    elif isinstance(x, float) and x.is_integer():
                        fixed.append(int(x))
                    else:
                        fixed.append(x)
                if fixed != v:
                    repairs.append(ValidationIssue(field=key, reason="ids given as text", repaired=True))
                out[key] = fixed
        pt = out.get("point")
        if isinstance(pt, dict) and {"x", "y"} <= set(pt):
            out["point"] = [pt["x"], pt["y"], pt.get("z", scene.bounds.floor_z)]
            repairs.append(ValidationIssue(field="point", reason="point given as {x, y, z}", repaired=True))
            pt = out["point"]
        if isinstance(pt, list) and len(pt) == 2 and all(isinstance(c, int | float) for c in pt):
            out["point"] = [float(pt[0]), float(pt[1]), scene.bounds.floor_z]
            repairs.append(
                ValidationIssue(field="point", reason="2-D point: the floor height was added", repaired=True)
            )
        elif isinstance(pt, list) and all(isinstance(c, int) and not isinstance(c, bool) for c in pt):
            out["point"] = [float(c) for c in pt]
        for key in (
            "standoff_m",
            "radius_m",
            "max_psnr_db",
            "max_coverage",
            "min_coverage",
            "min_quality_db",
            "max_quality_db",
        ):
            v = out.get(key)
            if isinstance(v, int) and not isinstance(v, bool):
                out[key] = float(v)
        if name == "navigate_to" and isinstance(out.get("standoff_m"), float):
            lo, hi = self.safety.min_standoff_m, self.safety.max_standoff_m
            v = out["standoff_m"]
            if v < lo or v > hi:
                out["standoff_m"] = min(max(v, lo), hi)
                repairs.append(
                    ValidationIssue(
                        field="standoff_m",
                        reason=f"{v} m clamped to {out['standoff_m']} m (robot limits)",
                        repaired=True,
                    )
                )
        if name == "highlight_objects" and "mode" not in out:
            out["mode"] = "set" if out.get("object_ids") else "clear"
            repairs.append(
                ValidationIssue(field="mode", reason=f"mode missing: '{out['mode']}' assumed", repaired=True)
            )
        if name == "highlight_objects" and out.get("mode") == "clear" and out.get("object_ids"):
            out["object_ids"] = []
            repairs.append(ValidationIssue(field="object_ids", reason="'clear' takes no ids", repaired=True))
        if name == "list_objects" and isinstance(out.get("label"), str):
            labels = {o.label.lower(): o.label for o in scene.active_objects}
            lab = out["label"]
            if lab not in labels.values() and lab.lower() in labels:
                out["label"] = labels[lab.lower()]
                repairs.append(
                    ValidationIssue(field="label", reason=f"label {lab!r} case-folded", repaired=True)
                )
        for k in [k for k, v in out.items() if v is None]:
            del out[k]
        return out

    @staticmethod
    def _clarify(
        original: Decision,
        question: str,
        reason: ClarifyReason,
        issues: list[ValidationIssue],
        repairs: list[ValidationIssue],
        candidates: list[int] | None = None,
    ) -> tuple[Decision, ValidationReport]:
        d = ClarifyDecision(
            question=question, reason=reason, candidates=list(dict.fromkeys(candidates or []))
        )
        return d, ValidationReport(
            ok=False, checked=True, repairs=tuple(repairs), issues=tuple(issues), original=original
        )


def _with_args(decision: Decision, name: str, args: dict[str, Any]) -> Decision:
    """The decision with the type-repaired arguments (ids as ints) for the referent check."""
    if isinstance(decision, MissionDecision):
        ids = [v for v in args.get("target_ids", []) if isinstance(v, int)]
        return MissionDecision(name=decision.name, arguments={"target_ids": ids})  # type: ignore[arg-type]
    return ToolCallDecision(name=name, arguments=args)


def _question(name: str, issue: ValidationIssue) -> str:
    if "required" in issue.reason or "exactly one" in issue.reason:
        return f"To {name.replace('_', ' ')} I need more: {issue.reason}."
    return f"I couldn't use that for {name.replace('_', ' ')}: {issue.field}: {issue.reason}."


def validation_error_text(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors(include_url=False))
