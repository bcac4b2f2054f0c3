"""MCP prompts for the useful workflows over the map, and ``completion/complete`` for their arguments
and for the resource templates' ``scene_id``, ``version`` and ``object_id``.

Prompts are built from the live map when they are fetched (the ids, labels and numbers in them are
the newest Scene Model's), so the model starts from facts instead of having to ask for them. Every bad
argument is an ``MCPError`` -32602 whose ``data`` names the field."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import mcp_types as mt
from mcp.shared.exceptions import MCPError

from tools import ToolContext, ToolError, execute

from ._mcp_resources import MIME, TEMPLATES, quality_uri

MAX_COMPLETIONS = 100


def invalid(field: str, message: str, error: str = "invalid_arguments") -> MCPError:
    return MCPError(mt.INVALID_PARAMS, message, {"error": error, "message": message, "field": field})


@dataclass(frozen=True)
class PromptSpec:
    prompt: mt.Prompt
    build: Callable[[ToolContext, dict[str, str]], mt.GetPromptResult]


def _text(text: str) -> mt.PromptMessage:
    return mt.PromptMessage(role="user", content=mt.TextContent(type="text", text=text))


def _int_arg(args: dict[str, str], name: str, lo: int, hi: int, default: int | None = None) -> int:
    raw = args.get(name)
    if raw is None or raw == "":
        if default is None:
            raise invalid(name, f"argument {name!r} is required")
        return default
    if not raw.strip().isdigit() or not lo <= int(raw) <= hi:
        raise invalid(name, f"argument {name!r} must be an integer in [{lo}, {hi}], got {raw[:40]!r}")
    return int(raw)


def _call(fn: Callable[[], Any], field: str) -> Any:
    try:
        return fn()
    except ToolError as exc:
        payload = exc.to_payload()
        raise MCPError(
            mt.INVALID_PARAMS, payload["message"], {**payload, "field": payload.get("field") or field}
        ) from exc


# -- the prompts --------------------------------------------------------------------------------------
def _inspect_worst(ctx: ToolContext, args: dict[str, str]) -> mt.GetPromptResult:
    count = _int_arg(args, "count", 1, 20, default=5)
    report = _call(lambda: execute(ctx, "quality_report", {}).model_dump(mode="json"), "count")
    objects = list(report.get("objects", []))[:count]
    lines = [
        f"- object {o['object']['id']} ({o['object']['label']}): {'; '.join(o['reasons'])} "
        f"(severity {o['severity']:.2f})"
        for o in objects
    ]
    body = "\n".join(lines) if lines else "(no object is below the quality thresholds)"
    text = (
        f"Inspect the {count} worst-reconstructed objects of the map (scene version "
        f"{report.get('scene_version')}).\nWorst first:\n{body}\n\n"
        "For each: call describe_object to see why (few views, low coverage), then propose ONE "
        "start_mission with mission='inspect' and their ids as target_ids. The robot only moves after the "
        "human operator confirms; tell them what the mission will do. Re-read the quality resource after "
        "the mission to check the improvement."
    )
    sid = ctx.config.scene_id
    resource = mt.EmbeddedResource(
        type="resource",
        resource=mt.TextResourceContents(uri=quality_uri(sid), mime_type=MIME, text=json.dumps(report)),
    )
    return mt.GetPromptResult(
        description=f"inspect the {count} worst-reconstructed objects",
        messages=[_text(text), mt.PromptMessage(role="user", content=resource)],
    )


def _changes_since(ctx: ToolContext, args: dict[str, str]) -> mt.GetPromptResult:
    since = _int_arg(args, "version", 1, 2**31 - 1)
    new = _call(lambda: ctx.view().scene, "version")
    if since not in ctx.store.versions(ctx.config.scene_id):
        raise invalid("version", f"version {since} does not exist (or was compacted)", "unknown_version")
    old = _call(lambda: ctx.view(since).scene, "version")
    old_by = {o.id: o for o in old.objects if o.status.value == "active"}
    new_by = {o.id: o for o in new.objects if o.status.value == "active"}
    added = sorted(new_by.keys() - old_by.keys())
    removed = sorted(old_by.keys() - new_by.keys())
    relabelled = sorted(i for i in new_by.keys() & old_by.keys() if new_by[i].label != old_by[i].label)
    moved = sorted(
        i
        for i in new_by.keys() & old_by.keys()
        if max(abs(a - b) for a, b in zip(new_by[i].centroid, old_by[i].centroid, strict=True)) > 0.05
    )
    merges = [m for m in ctx.store.merges_since(since, ctx.config.scene_id) if m.version <= new.version]
    splits = [s for s in ctx.store.splits_since(since, ctx.config.scene_id) if s.version <= new.version]

    def names(ids: Sequence[int], by: dict[int, Any]) -> str:
        return ", ".join(f"{i} ({by[i].label})" for i in ids) or "none"

    facts = (
        f"Scene Model versions {since} -> {new.version}:\n"
        f"- added: {names(added, new_by)}\n- gone: {names(removed, old_by)}\n"
        f"- relabelled: "
        + (", ".join(f"{i} ({old_by[i].label} -> {new_by[i].label})" for i in relabelled) or "none")
        + f"\n- moved more than 5 cm: {names(moved, new_by)}\n"
        f"- merges: {', '.join(f'{m.absorbed_id} into {m.survivor_id} (v{m.version})' for m in merges) or 'none'}\n"
        f"- splits: {', '.join(f'{s.source_id} into {list(s.result_ids)} (v{s.version})' for s in splits) or 'none'}"
    )
    text = (
        f"Summarise for the operator what changed in the map since version {since}, in a few sentences, "
        "most important first (ids that were merged now answer as their survivor).\n\n" + facts
    )
    return mt.GetPromptResult(description=f"what changed since version {since}", messages=[_text(text)])


def _find_and_approach(ctx: ToolContext, args: dict[str, str]) -> mt.GetPromptResult:
    label = (args.get("label") or "").strip()
    if not label or len(label) > 100:
        raise invalid("label", "argument 'label' is required (1-100 characters)")
    found = _call(lambda: execute(ctx, "find_objects", {"query": label}).model_dump(mode="json"), "label")
    lines = []
    for h in found["matches"][:10]:
        o = h.get("object", h)
        lines.append(f"- object {o.get('id')} ({o.get('label')})")
    facts = "\n".join(lines) if lines else "(nothing in the map matches yet)"
    text = (
        f"Find the {label} in the map and drive the robot to it.\nCandidates now:\n{facts}\n\n"
        "If there is more than one, ask the operator which one (describe where each is, e.g. with "
        "spatial_query) instead of guessing; if there is none, say so. Then call navigate_to with that "
        "object_id. The robot moves only after the operator confirms."
    )
    return mt.GetPromptResult(description=f"find and approach a {label}", messages=[_text(text)])


PROMPTS: dict[str, PromptSpec] = {
    "inspect_worst_objects": PromptSpec(
        mt.Prompt(
            name="inspect_worst_objects",
            title="Inspect the worst-reconstructed objects",
            description="Plan an inspection mission over the objects whose reconstruction quality is worst.",
            arguments=[
                mt.PromptArgument(
                    name="count", description="how many objects (1-20, default 5)", required=False
                )
            ],
        ),
        _inspect_worst,
    ),
    "changes_since": PromptSpec(
        mt.Prompt(
            name="changes_since",
            title="Summarise what changed since version N",
            description="Summarise the map's changes (added, gone, relabelled, moved, merged) since a version.",
            arguments=[mt.PromptArgument(name="version", description="the earlier version", required=True)],
        ),
        _changes_since,
    ),
    "find_and_approach": PromptSpec(
        mt.Prompt(
            name="find_and_approach",
            title="Find and approach <label>",
            description="Find an object by label (or description) and propose driving the robot to it.",
            arguments=[
                mt.PromptArgument(name="label", description="what to look for, e.g. 'chair'", required=True)
            ],
        ),
        _find_and_approach,
    ),
}


def get_prompt(ctx: ToolContext, name: str, arguments: dict[str, str] | None) -> mt.GetPromptResult:
    spec = PROMPTS.get(name)
    if spec is None:
        raise invalid(
            "name", f"unknown prompt {name[:100]!r}; prompts: {', '.join(PROMPTS)}", "unknown_prompt"
        )
    args = dict(arguments or {})
    allowed = {a.name for a in spec.prompt.arguments or []}
    extra = sorted(set(args) - allowed)
    if extra:
        raise invalid(extra[0], f"prompt {name!r} has no argument {extra[0][:100]!r}")
    return spec.build(ctx, args)


# -- completion ---------------------------------------------------------------------------------------
def _match(values: Sequence[str], prefix: str) -> mt.Completion:
    p = prefix.lower()
    hits = [v for v in values if v.lower().startswith(p)]
    return mt.Completion(values=hits[:MAX_COMPLETIONS], total=len(hits), has_more=len(hits) > MAX_COMPLETIONS)


def _versions(ctx: ToolContext) -> list[str]:
    return [str(v) for v in sorted(ctx.store.versions(ctx.config.scene_id), reverse=True)]


def _object_ids(ctx: ToolContext) -> list[str]:
    try:
        view = ctx.view()
    except ToolError:
        return []
    return [str(o.id) for o in view.scene.objects if o.status.value == "active"]


def _labels(ctx: ToolContext) -> list[str]:
    try:
        return sorted(ctx.view().labels)
    except ToolError:
        return []


def complete(ctx: ToolContext, params: mt.CompleteRequestParams) -> mt.CompleteResult:
    ref = params.ref
    arg = params.argument.name
    value = params.argument.value
    if len(value) > 200:
        raise invalid("argument.value", "the partial value is longer than 200 characters")
    sources: dict[str, Callable[[], list[str]]]
    if isinstance(ref, mt.PromptReference):
        spec = PROMPTS.get(ref.name)
        if spec is None:
            raise invalid("ref.name", f"unknown prompt {ref.name[:100]!r}", "unknown_prompt")
        sources = {
            "count": lambda: ["1", "3", "5", "10", "20"],
            "version": lambda: _versions(ctx),
            "label": lambda: _labels(ctx),
        }
        allowed = {a.name for a in spec.prompt.arguments or []}
    else:
        templates = {t.uri_template for t in TEMPLATES}
        if ref.uri not in templates:
            raise invalid("ref.uri", f"unknown resource template {ref.uri[:200]!r}", "unknown_template")
        sources = {
            "scene_id": lambda: [ctx.config.scene_id],
            "version": lambda: _versions(ctx),
            "object_id": lambda: _object_ids(ctx),
        }
        allowed = {part.split("}")[0] for part in ref.uri.split("{")[1:]}
    if arg not in allowed:
        raise invalid("argument.name", f"{arg[:100]!r} is not an argument of this prompt or template")
    return mt.CompleteResult(completion=_match(sources[arg](), value))
