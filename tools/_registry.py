"""What a tool is: ``ToolSpec`` (argument model, result model, docstring, annotations) and the
``@tool`` decorator that makes one from a typed function. ``tools._catalog`` collects them.

The JSON Schemas (Draft 2020-12) are generated from the pydantic models, never written by hand;
``tests/tools/snapshots/schemas.json`` pins them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict

from ._scope import CallScope
from ._types import ArgsModel, ResultModel

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

A = TypeVar("A", bound=ArgsModel)
R = TypeVar("R", bound=ResultModel)


class ToolKind(StrEnum):
    READ = "read"  # reads the Scene Model, the memory or the robot state; changes nothing
    SESSION = "session"  # changes session state (highlights, viewpoint) or the memory
    ROBOT = "robot"  # directs the robot: creates a pending proposal (cancel acts at once)


class ToolAnnotations(BaseModel):
    """What a tool may do. ``needs_confirmation``: its effect waits for an operator's acceptance."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    read_only: bool
    session: bool
    robot: bool
    needs_confirmation: bool
    idempotent: bool

    def mcp_hints(self) -> dict[str, bool]:
        """The MCP ``ToolAnnotations`` hints (readOnlyHint, destructiveHint, ...)."""
        return {
            "readOnlyHint": self.read_only,
            "destructiveHint": self.robot,
            "idempotentHint": self.idempotent,
            "openWorldHint": self.robot,
        }


@dataclass(frozen=True)
class ToolSpec(Generic[A, R]):
    """One tool: its models (the JSON Schemas), its description (the docstring) and what it may do."""

    name: str
    kind: ToolKind
    args_model: type[A]
    result_model: type[R]
    description: str
    annotations: ToolAnnotations
    fn: Callable[[CallScope, A], R] = field(repr=False)

    def input_schema(self) -> dict[str, Any]:
        return _schema(self.args_model)

    def output_schema(self) -> dict[str, Any]:
        return _schema(self.result_model)

    def describe(self) -> dict[str, Any]:
        """The wire description served by ``GET /v1/tools``."""
        return {
            "name": self.name,
            "kind": self.kind.value,
            "description": self.description,
            "annotations": self.annotations.model_dump(),
            "input_schema": self.input_schema(),
            "output_schema": self.output_schema(),
        }


def _schema(model: type[BaseModel]) -> dict[str, Any]:
    schema = model.model_json_schema(mode="validation" if issubclass(model, ArgsModel) else "serialization")
    return {"$schema": JSON_SCHEMA_DIALECT, **schema}


def tool(
    kind: ToolKind, args: type[A], result: type[R], *, idempotent: bool | None = None
) -> Callable[[Callable[[CallScope, A], R]], ToolSpec[A, R]]:
    """Make ``fn`` a tool named after the function; its docstring is the description."""

    def decorator(fn: Callable[[CallScope, A], R]) -> ToolSpec[A, R]:
        name = fn.__name__
        doc = (fn.__doc__ or "").strip()
        if not doc:
            raise RuntimeError(f"tool {name!r} needs a docstring: it is the description the model reads")
        ann = ToolAnnotations(
            read_only=kind is ToolKind.READ,
            session=kind is ToolKind.SESSION,
            robot=kind is ToolKind.ROBOT,
            needs_confirmation=kind is ToolKind.ROBOT and name != "cancel_mission",
            idempotent=(kind is ToolKind.READ) if idempotent is None else idempotent,
        )
        return ToolSpec(
            name=name,
            kind=kind,
            args_model=args,
            result_model=result,
            description=" ".join(doc.split()),
            annotations=ann,
            fn=fn,
        )

    return decorator
