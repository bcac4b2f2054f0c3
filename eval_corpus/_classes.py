"""The object classes the evaluation scenes are built from: sizes, shapes, colours, label confusions.

Sizes are full extents in metres (x, y, z) as ``(low, high)`` ranges. ``role`` says where an object
goes: ``floor`` (stands on the floor), ``support`` (stands on the floor and carries small objects),
``small`` (on a support, or on the floor when none fits), ``wall`` (against a wall, raised).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

Role = Literal["floor", "support", "small", "wall"]
Range = tuple[float, float]


class ClassSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    label: str
    size: tuple[Range, Range, Range]
    role: Role
    primitive: Literal["box", "cylinder", "sphere"] = "box"
    colors: tuple[str, ...] = ("grey",)
    confusions: tuple[str, ...] = ()
    supports: tuple[str, ...] = ()  # for small objects: labels of supports they may stand on
    wall_z: float = 0.0  # for wall objects: height of the centre above the floor


COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.8, 0.1, 0.1),
    "blue": (0.1, 0.2, 0.8),
    "green": (0.1, 0.6, 0.2),
    "white": (0.95, 0.95, 0.95),
    "black": (0.05, 0.05, 0.05),
    "grey": (0.5, 0.5, 0.5),
    "brown": (0.45, 0.3, 0.15),
    "yellow": (0.9, 0.8, 0.1),
    "orange": (0.95, 0.5, 0.1),
}

_TABLES = ("table", "desk", "coffee table", "side table", "workbench", "counter", "cabinet")


def _c(label: str, size: tuple[Range, Range, Range], role: Role, **kw: object) -> ClassSpec:
    return ClassSpec(label=label, size=size, role=role, **kw)  # type: ignore[arg-type]


CLASSES: dict[str, ClassSpec] = {
    c.label: c
    for c in (
        _c(
            "chair",
            ((0.45, 0.55), (0.45, 0.55), (0.8, 1.0)),
            "floor",
            colors=("black", "brown", "blue", "red"),
            confusions=("stool", "armchair"),
        ),
        _c(
            "armchair",
            ((0.75, 0.9), (0.75, 0.9), (0.85, 0.95)),
            "floor",
            colors=("green", "brown", "grey"),
            confusions=("sofa", "chair"),
        ),
        _c(
            "sofa",
            ((1.8, 2.2), (0.8, 0.95), (0.8, 0.9)),
            "floor",
            colors=("grey", "blue", "brown"),
            confusions=("armchair", "bed"),
        ),
        _c(
            "stool",
            ((0.32, 0.4), (0.32, 0.4), (0.6, 0.7)),
            "floor",
            primitive="cylinder",
            colors=("black", "grey", "red"),
            confusions=("chair", "side table"),
        ),
        _c(
            "table",
            ((1.2, 1.8), (0.7, 0.9), (0.72, 0.76)),
            "support",
            colors=("brown", "white"),
            confusions=("desk",),
        ),
        _c(
            "desk",
            ((1.2, 1.6), (0.6, 0.8), (0.72, 0.76)),
            "support",
            colors=("white", "brown", "grey"),
            confusions=("table",),
        ),
        _c(
            "coffee table",
            ((0.9, 1.2), (0.5, 0.6), (0.4, 0.45)),
            "support",
            colors=("brown", "black"),
            confusions=("table",),
        ),
        _c(
            "side table",
            ((0.42, 0.5), (0.42, 0.5), (0.5, 0.6)),
            "support",
            colors=("brown", "white"),
            confusions=("stool", "cabinet"),
        ),
        _c(
            "workbench",
            ((1.6, 2.0), (0.75, 0.85), (0.88, 0.92)),
            "support",
            colors=("grey", "brown"),
            confusions=("table", "desk"),
        ),
        _c(
            "counter",
            ((1.8, 2.4), (0.6, 0.65), (0.88, 0.92)),
            "support",
            colors=("white", "grey"),
            confusions=("table", "cabinet"),
        ),
        _c(
            "cabinet",
            ((0.8, 1.2), (0.45, 0.6), (0.9, 1.1)),
            "support",
            colors=("grey", "white", "brown"),
            confusions=("bookshelf", "counter"),
        ),
        _c(
            "tv stand",
            ((1.4, 1.6), (0.4, 0.5), (0.45, 0.55)),
            "support",
            colors=("black", "brown"),
            confusions=("cabinet", "coffee table"),
        ),
        _c(
            "shelving unit",
            ((1.8, 2.2), (0.5, 0.65), (2.0, 2.3)),
            "support",
            colors=("grey", "orange", "blue"),
            confusions=("bookshelf", "cabinet"),
        ),
        _c(
            "pallet",
            ((1.15, 1.25), (0.75, 0.85), (0.13, 0.16)),
            "support",
            colors=("brown",),
            confusions=("box", "crate"),
        ),
        _c(
            "bookshelf",
            ((0.8, 1.0), (0.3, 0.4), (1.8, 2.0)),
            "floor",
            colors=("brown", "white"),
            confusions=("cabinet", "shelving unit"),
        ),
        _c(
            "plant",
            ((0.3, 0.5), (0.3, 0.5), (0.5, 1.3)),
            "floor",
            primitive="cylinder",
            colors=("green",),
            confusions=("vase", "lamp"),
        ),
        _c(
            "lamp",
            ((0.3, 0.4), (0.3, 0.4), (1.4, 1.7)),
            "floor",
            primitive="cylinder",
            colors=("white", "black", "yellow"),
            confusions=("plant",),
        ),
        _c(
            "trash can",
            ((0.3, 0.4), (0.3, 0.4), (0.45, 0.6)),
            "floor",
            primitive="cylinder",
            colors=("grey", "black", "blue"),
            confusions=("bucket", "barrel"),
        ),
        _c(
            "fire extinguisher",
            ((0.14, 0.18), (0.14, 0.18), (0.45, 0.6)),
            "floor",
            primitive="cylinder",
            colors=("red",),
            confusions=("bottle", "traffic cone"),
        ),
        _c(
            "printer",
            ((0.45, 0.55), (0.4, 0.5), (0.3, 0.4)),
            "floor",
            colors=("white", "grey"),
            confusions=("box", "microwave"),
        ),
        _c(
            "fridge",
            ((0.65, 0.75), (0.65, 0.75), (1.7, 1.9)),
            "floor",
            colors=("white", "grey"),
            confusions=("cabinet",),
        ),
        _c(
            "barrel",
            ((0.55, 0.62), (0.55, 0.62), (0.85, 0.95)),
            "floor",
            primitive="cylinder",
            colors=("blue", "yellow", "red"),
            confusions=("trash can",),
        ),
        _c(
            "traffic cone",
            ((0.28, 0.32), (0.28, 0.32), (0.45, 0.55)),
            "floor",
            primitive="cylinder",
            colors=("orange",),
            confusions=("fire extinguisher", "lamp"),
        ),
        _c(
            "ladder",
            ((0.45, 0.55), (0.08, 0.12), (1.8, 2.2)),
            "floor",
            colors=("grey", "yellow"),
            confusions=("shelving unit",),
        ),
        _c(
            "crate",
            ((0.55, 0.7), (0.4, 0.5), (0.3, 0.45)),
            "floor",
            colors=("brown", "blue"),
            confusions=("box", "pallet"),
        ),
        _c(
            "tv",
            ((1.0, 1.3), (0.06, 0.1), (0.6, 0.75)),
            "small",
            colors=("black",),
            confusions=("monitor",),
            supports=("tv stand",),
        ),
        _c(
            "whiteboard",
            ((1.6, 2.0), (0.04, 0.06), (1.0, 1.2)),
            "wall",
            colors=("white",),
            confusions=("tv", "window"),
            wall_z=1.5,
        ),
        _c(
            "monitor",
            ((0.5, 0.6), (0.15, 0.2), (0.35, 0.45)),
            "small",
            colors=("black", "grey"),
            confusions=("tv", "laptop"),
            supports=("desk", "workbench", "table"),
        ),
        _c(
            "keyboard",
            ((0.42, 0.46), (0.13, 0.16), (0.025, 0.035)),
            "small",
            colors=("black", "white"),
            confusions=("book", "laptop"),
            supports=("desk",),
        ),
        _c(
            "laptop",
            ((0.32, 0.36), (0.22, 0.25), (0.02, 0.03)),
            "small",
            colors=("grey", "black"),
            confusions=("book", "keyboard"),
            supports=("desk", "table", "workbench", "coffee table"),
        ),
        _c(
            "cup",
            ((0.07, 0.09), (0.07, 0.09), (0.09, 0.11)),
            "small",
            primitive="cylinder",
            colors=("white", "red", "blue", "yellow"),
            confusions=("mug", "bottle"),
            supports=_TABLES,
        ),
        _c(
            "bottle",
            ((0.06, 0.08), (0.06, 0.08), (0.22, 0.3)),
            "small",
            primitive="cylinder",
            colors=("green", "blue", "white"),
            confusions=("cup", "vase"),
            supports=_TABLES,
        ),
        _c(
            "book",
            ((0.15, 0.24), (0.2, 0.3), (0.025, 0.05)),
            "small",
            colors=("red", "blue", "green", "yellow"),
            confusions=("box", "laptop"),
            supports=(*_TABLES, "bookshelf"),
        ),
        _c(
            "vase",
            ((0.13, 0.18), (0.13, 0.18), (0.25, 0.35)),
            "small",
            primitive="cylinder",
            colors=("white", "blue"),
            confusions=("bottle", "plant"),
            supports=("coffee table", "side table", "table", "cabinet"),
        ),
        _c(
            "box",
            ((0.3, 0.6), (0.3, 0.5), (0.25, 0.5)),
            "small",
            colors=("brown", "white"),
            confusions=("crate", "printer"),
            supports=("shelving unit", "pallet", "table", "workbench"),
        ),
        _c(
            "toolbox",
            ((0.45, 0.55), (0.22, 0.28), (0.22, 0.28)),
            "small",
            colors=("red", "orange", "blue"),
            confusions=("box",),
            supports=("workbench", "shelving unit", "table"),
        ),
        _c(
            "microscope",
            ((0.22, 0.28), (0.28, 0.34), (0.38, 0.45)),
            "small",
            colors=("white", "black"),
            confusions=("lamp",),
            supports=("workbench", "table"),
        ),
        _c(
            "oscilloscope",
            ((0.32, 0.38), (0.28, 0.32), (0.18, 0.22)),
            "small",
            colors=("grey", "blue"),
            confusions=("monitor", "box"),
            supports=("workbench",),
        ),
        _c(
            "microwave",
            ((0.48, 0.52), (0.33, 0.38), (0.28, 0.32)),
            "small",
            colors=("white", "black"),
            confusions=("box", "printer"),
            supports=("counter",),
        ),
        _c(
            "kettle",
            ((0.18, 0.22), (0.14, 0.17), (0.22, 0.27)),
            "small",
            colors=("white", "black"),
            confusions=("bottle",),
            supports=("counter",),
        ),
        _c(
            "helmet",
            ((0.24, 0.26), (0.24, 0.26), (0.24, 0.26)),
            "small",
            primitive="sphere",
            colors=("yellow", "white"),
            confusions=("ball",),
            supports=("shelving unit", "workbench"),
        ),
        _c(
            "ball",
            ((0.21, 0.23), (0.21, 0.23), (0.21, 0.23)),
            "floor",
            primitive="sphere",
            colors=("red", "blue", "yellow"),
            confusions=("helmet",),
        ),
        _c(
            "backpack",
            ((0.28, 0.34), (0.18, 0.24), (0.4, 0.5)),
            "floor",
            colors=("black", "blue", "red"),
            confusions=("bag", "box"),
        ),
    )
}
