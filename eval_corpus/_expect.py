"""Small constructors of expected decisions and argument specs used by the intents."""

from __future__ import annotations

from typing import Any

from scene_model import SceneObject

from ._cases import ArgSpec, ExpectedDecision, Vec3
from ._facts import Facts


def call(name: str, free: tuple[str, ...] = (), **args: ArgSpec) -> ExpectedDecision:
    return ExpectedDecision(kind="tool_call", name=name, arguments=dict(args), free_arguments=list(free))


def mission(name: str, targets: list[list[int]], ordered: bool = False) -> ExpectedDecision:
    return ExpectedDecision(
        kind="mission",
        name=name,
        arguments={"target_ids": ArgSpec(type="object_ids", targets=targets, ordered=ordered)},
    )


def clarify() -> ExpectedDecision:
    return ExpectedDecision(kind="clarify")


def refuse() -> ExpectedDecision:
    return ExpectedDecision(kind="refuse")


def no_call() -> ExpectedDecision:
    return ExpectedDecision(kind="no_call")


def confirm(accept: bool) -> ExpectedDecision:
    return ExpectedDecision(kind="confirm", accept=accept)


def oid(f: Facts, obj: SceneObject, required: bool = True) -> ArgSpec:
    return ArgSpec(type="object_id", any_of=list(f.ids(obj)), required=required)


def oids(f: Facts, objs: list[SceneObject], ordered: bool = False) -> ArgSpec:
    return ArgSpec(type="object_ids", targets=[f.ids(o) for o in objs], ordered=ordered)


def s(*values: str, required: bool = True) -> ArgSpec:
    return ArgSpec(type="string", any_of=list(values), required=required)


def enum(*values: str, required: bool = True) -> ArgSpec:
    return ArgSpec(type="enum", any_of=list(values), required=required)


def num(value: float, tol: float = 1e-6, required: bool = True) -> ArgSpec:
    return ArgSpec(type="number", any_of=[value], tolerance=tol, required=required)


def integer(value: int, required: bool = True) -> ArgSpec:
    return ArgSpec(type="integer", any_of=[value], required=required)


def text(*keywords: str) -> ArgSpec:
    return ArgSpec(type="text", keywords=list(keywords))


def point(p: Vec3, tol: float = 0.3, xy_only: bool = True) -> ArgSpec:
    return ArgSpec(type="point", any_of=[list(p)], tolerance=tol, xy_only=xy_only)


def tool_decision(name: str, **arguments: Any) -> dict[str, Any]:
    """A history decision as the router would have emitted it (router Decision JSON)."""
    return {"kind": "tool_call", "name": name, "arguments": arguments}


def plural(label: str) -> str:
    if label.endswith(("x", "s", "ch", "sh")):
        return label + "es"
    if label.endswith("y") and not label.endswith(("ay", "ey", "oy")):
        return label[:-1] + "ies"
    return label + "s"
