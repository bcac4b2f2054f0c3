"""Default argument values of every tool, read from the tools' own argument models."""

from __future__ import annotations

from functools import cache
from typing import Any

from pydantic_core import PydanticUndefined


@cache
def tool_defaults(name: str) -> dict[str, Any]:
    """``{argument: default}`` for tool ``name`` (empty for an unknown tool)."""
    from tools import get_registry

    spec = get_registry().get(name)
    if spec is None:
        return {}
    out: dict[str, Any] = {}
    for arg, info in spec.args_model.model_fields.items():
        if info.default is not PydanticUndefined:
            out[arg] = info.default
        elif info.default_factory is not None:
            out[arg] = info.default_factory()  # type: ignore[call-arg]
    return out
