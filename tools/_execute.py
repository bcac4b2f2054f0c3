"""Validate and run one tool call: typed errors with field paths; nothing runs on bad input."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from scene_model import StoreRuntimeError

from ._catalog import REGISTRY
from ._context import ToolContext
from ._errors import FieldIssue, StoreFailureError, ToolArgumentError, ToolError, UnknownToolError
from ._registry import ToolSpec
from ._scope import CallScope
from ._session import DialogueTurn
from ._types import ArgsModel, ResultModel


def issues_from_validation(exc: ValidationError) -> list[FieldIssue]:
    out = []
    for err in exc.errors(include_url=False):
        loc = ".".join(str(p) for p in err["loc"]) or "arguments"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown argument"
        out.append(FieldIssue(field=loc, reason=msg, type=err["type"]))
    return out


def validate_arguments(name: str, arguments: dict[str, Any] | None) -> tuple[ToolSpec[Any, Any], ArgsModel]:
    """The tool's spec and its validated argument model; ``UnknownToolError`` / ``ToolArgumentError``."""
    spec = REGISTRY.get(name)
    if spec is None:
        raise UnknownToolError(f"no tool named {name!r}; known tools: {', '.join(REGISTRY)}", field="name")
    if arguments is None:
        arguments = {}
    if not isinstance(arguments, dict):
        raise ToolArgumentError("arguments must be a JSON object", field="arguments")
    try:
        args = spec.args_model.model_validate(arguments)
    except ValidationError as exc:
        issues = issues_from_validation(exc)
        first = issues[0] if issues else FieldIssue(field="arguments", reason="invalid")
        summary = "; ".join(f"{i.field}: {i.reason}" for i in issues)
        raise ToolArgumentError(
            f"invalid arguments for {name}: {summary}", field=first.field, issues=issues
        ) from None
    return spec, args


def execute(
    ctx: ToolContext,
    name: str,
    arguments: dict[str, Any] | None,
    session_id: str = "default",
    *,
    create_session: bool = True,
) -> ResultModel:
    """Validate ``arguments`` against tool ``name`` and run it; returns the tool's result model.

    ``create_session=False``: a session nobody opened is not created (its state is thrown away).

    Raises a ``ToolError`` subclass (client mistake, nothing executed) or a ``ToolRuntimeError``.
    """
    _spec, args = validate_arguments(name, arguments)
    return run_validated(ctx, name, args, session_id, create_session=create_session)


def run_validated(
    ctx: ToolContext,
    name: str,
    args: ArgsModel,
    session_id: str = "default",
    *,
    create_session: bool = True,
) -> ResultModel:
    """Run tool ``name`` on arguments already validated into its argument model (``validate_arguments``,
    ``router.ToolCallDecision.typed_arguments``); ``ToolArgumentError`` when they are another model."""
    spec = REGISTRY.get(name)
    if spec is None:
        raise UnknownToolError(f"no tool named {name!r}; known tools: {', '.join(REGISTRY)}", field="name")
    if type(args) is not spec.args_model:
        raise ToolArgumentError(
            f"{name} takes {spec.args_model.__name__}, not {type(args).__name__}", field="arguments"
        )
    scope = CallScope(ctx, session_id, create_session=create_session)
    dumped = args.model_dump(mode="json", exclude_defaults=True)
    try:
        result: ResultModel = spec.fn(scope, args)
    except ToolError as exc:
        scope.session.add_turn(
            DialogueTurn(
                role="tool", text=str(exc), timestamp=ctx.clock.now(), tool=name, arguments=dumped, ok=False
            )
        )
        _save(ctx, session_id)
        raise
    except StoreRuntimeError as exc:
        raise StoreFailureError(f"the scene store failed: {exc.reason}") from exc
    scope.session.add_turn(
        DialogueTurn(role="tool", text="ok", timestamp=ctx.clock.now(), tool=name, arguments=dumped, ok=True)
    )
    _save(ctx, session_id)
    return result


def _save(ctx: ToolContext, session_id: str) -> None:
    try:
        ctx.save_session(session_id)
    except StoreRuntimeError as exc:
        raise StoreFailureError(f"the session store failed: {exc.reason}") from exc
