"""The tool catalogue: every tool of ``tools._impl_*``, by name, in a read-only mapping.

Read tools come first, then the session tools, then the robot tools (the order ``GET /v1/tools``,
MCP ``tools/list`` and the prompts list them in).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Any

from . import _impl_read, _impl_robot, _impl_session
from ._registry import ToolKind, ToolSpec

_KIND_ORDER = {ToolKind.READ: 0, ToolKind.SESSION: 1, ToolKind.ROBOT: 2}


def build_registry(specs: Iterable[ToolSpec[Any, Any]]) -> Mapping[str, ToolSpec[Any, Any]]:
    """name -> spec, ordered by kind (stable within a kind); a name given twice is a developer error."""
    out: dict[str, ToolSpec[Any, Any]] = {}
    for spec in sorted(specs, key=lambda s: _KIND_ORDER[s.kind]):
        if spec.name in out:
            raise RuntimeError(f"tool {spec.name!r} registered twice")
        out[spec.name] = spec
    return MappingProxyType(out)


REGISTRY: Mapping[str, ToolSpec[Any, Any]] = build_registry(
    [*_impl_read.TOOLS, *_impl_session.TOOLS, *_impl_robot.TOOLS]
)


def get_registry() -> Mapping[str, ToolSpec[Any, Any]]:
    """Every tool, by name (read tools first, then session, then robot); read-only."""
    return REGISTRY


def tool_schemas() -> dict[str, dict[str, Any]]:
    """name -> {input_schema, output_schema, annotations, description}: what the snapshot test pins."""
    return {name: spec.describe() for name, spec in REGISTRY.items()}
