"""Object attributes: colour naming in CIELAB, size classes, support, and the 1.0 -> 1.1 migration."""

from __future__ import annotations

import json
import random

from scene_model import (
    AABB,
    COLOR_TABLE,
    SCHEMA_VERSION,
    SceneBounds,
    SceneModel,
    SceneObject,
    dominant_color,
    make_snapshot,
    migrate_document,
    with_attributes,
)


def _shaded(rgb: tuple[float, float, float], n: int = 80, seed: int = 0) -> list[tuple[float, ...]]:
    rng = random.Random(seed)
    return [tuple(min(1.0, c * rng.uniform(0.55, 1.1)) for c in rgb) for _ in range(n)]


def test_every_table_colour_names_itself_under_shading() -> None:
    for name, rgb in COLOR_TABLE.items():
        col = dominant_color(_shaded(rgb))
        assert col is not None and col.name == name, (name, col)
        assert 0.0 < col.confidence <= 1.0


def test_median_ignores_stray_pixels_and_greys_stay_grey() -> None:
    red = _shaded((0.8, 0.1, 0.1))
    wall = [(0.9, 0.9, 0.85)] * 20  # 20 % of the samples are the wall behind it
    col = dominant_color(red + wall)
    assert col is not None and col.name == "red"
    assert dominant_color([(0.52, 0.5, 0.55)] * 10).name == "grey"  # type: ignore[union-attr]
    assert dominant_color([]) is None


def _obj(oid: int, label: str, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> SceneObject:
    c = tuple((a + b) / 2 for a, b in zip(lo, hi, strict=True))
    return SceneObject(
        id=oid,
        label=label,
        label_confidence=0.9,
        centroid=c,  # type: ignore[arg-type]
        aabb=AABB(min=lo, max=hi),
        coverage=0.8,
        first_seen=0.0,
        last_seen=1.0,
    )


def test_size_class_and_support_from_the_boxes() -> None:
    scene = SceneModel(
        version=1,
        timestamp=1.0,
        bounds=SceneBounds(aabb=AABB(min=(0, 0, 0), max=(5, 5, 3))),
        objects=(
            _obj(1, "table", (1.0, 1.0, 0.0), (2.0, 2.0, 0.75)),
            _obj(2, "cup", (1.4, 1.4, 0.75), (1.5, 1.5, 0.85)),
            _obj(3, "cup", (3.0, 3.0, 0.0), (3.1, 3.1, 0.1)),
            _obj(4, "cup", (4.0, 4.0, 0.0), (4.4, 4.4, 0.4)),
        ),
    )
    got = {o.id: o.attributes for o in with_attributes(scene).objects}
    assert got[2] is not None and got[2].support is not None
    assert got[2].support.kind == "object" and got[2].support.object_id == 1
    assert got[3].support.kind == "floor"  # type: ignore[union-attr]
    assert got[4].size.size_class == "large" and got[3].size.size_class == "medium"  # type: ignore[union-attr]
    assert got[1].size.height == 0.75 and got[1].size.footprint_m2 == 1.0  # type: ignore[union-attr]


def test_support_is_the_base_whose_top_meets_the_bottom() -> None:
    """A vase standing on the table beside (and overlapping) a book that reaches 4 cm higher stands on
    the table; a cup on top of the book stands on the book."""
    scene = SceneModel(
        version=1,
        timestamp=1.0,
        bounds=SceneBounds(aabb=AABB(min=(0, 0, 0), max=(5, 5, 3))),
        objects=(
            _obj(1, "table", (1.0, 1.0, 0.0), (2.0, 2.0, 0.52)),
            _obj(2, "book", (1.1, 1.1, 0.52), (1.35, 1.35, 0.56)),
            _obj(3, "vase", (1.25, 1.25, 0.52), (1.45, 1.45, 0.8)),
            _obj(4, "cup", (1.15, 1.15, 0.56), (1.22, 1.22, 0.66)),
        ),
    )
    got = {o.id: o.attributes for o in with_attributes(scene).objects}
    assert got[3].support.object_id == 1  # type: ignore[union-attr]
    assert got[4].support.object_id == 2  # type: ignore[union-attr]


def test_a_1_0_document_migrates_and_reads_back() -> None:
    snap = make_snapshot(6, seed=3)
    doc = json.loads(snap.model_dump_json())
    doc["schema_version"] = "1.0"
    for o in doc["objects"]:
        del o["attributes"]  # a 1.0 object has no attributes field at all
    assert migrate_document(doc)["schema_version"] == SCHEMA_VERSION  # type: ignore[index]
    back = SceneModel.model_validate(doc)
    assert back.schema_version == "1.1" and all(o.attributes is None for o in back.objects)
    assert SceneModel.model_validate_json(json.dumps(doc)).objects == back.objects


def test_a_store_with_1_0_headers_reads_as_1_1(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from sqlalchemy import create_engine, text

    from scene_model import open_store

    url = f"sqlite:///{tmp_path / 'old.db'}"
    st = open_store(url)
    st.publish(make_snapshot(5, seed=1))
    st.close()
    eng = create_engine(url)
    with eng.begin() as conn:  # what a store written by schema 1.0 code holds
        n = conn.execute(
            text("UPDATE scene_version SET header_json = replace(header_json, '\"1.1\"', '\"1.0\"')")
        ).rowcount
    assert n == 1
    st = open_store(url)
    assert st.latest().schema_version == "1.1"
    st.close()
