"""The referring-expression resolver on the hand-made room (tests/router/router_scenes.py): the robot at
(4, 0.8) looks along +y, so its left is -x; chairs 1, 2, 3 stand at x = 2, 4, 6."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from router_scenes import REFERRING_PLACES, obj, referring_room, room

from router import Router, RouterInput
from router._linking import LabelIndex, Linker
from router._referring import ReferringResolver
from scene_model import SceneModel

DOC = Path(__file__).resolve().parents[2] / "docs" / "router.md"


@pytest.fixture(scope="module")
def scene() -> SceneModel:
    return referring_room()


def _resolver(scene: SceneModel, operator: tuple[float, float, float] | None = None) -> ReferringResolver:
    lk = Linker(scene, places=REFERRING_PLACES, operator_position=operator)
    return lk.referring


def _best(scene: SceneModel, text: str, **kw: object) -> int | None:
    return _resolver(scene, **kw).resolve(text).best  # type: ignore[arg-type]


def _doc_examples() -> list[tuple[str, str]]:
    """The ``expression -> outcome`` lines of docs/router.md's referring-examples block."""
    text = DOC.read_text()
    block = re.search(r"<!-- referring-examples -->\n```text\n(.*?)```", text, re.S)
    assert block is not None, "docs/router.md lost its referring-examples block"
    out = []
    for line in block.group(1).splitlines():
        if "->" in line:
            expr, want = (p.strip() for p in line.split("->", 1))
            out.append((expr, want))
    return out


@pytest.mark.parametrize(("expr", "want"), _doc_examples())
def test_documented_examples(scene: SceneModel, expr: str, want: str) -> None:
    res = _resolver(scene).resolve(expr)
    if want.startswith("ambiguous"):
        assert res.status == "ambiguous", (res.status, res.candidates)
        ids = [int(x) for x in re.findall(r"\d+", want)]
        assert sorted(res.tied) == sorted(ids)
    elif want.startswith("none"):
        assert res.status == "none"
        assert res.missing is not None and want.split(":", 1)[1].strip() in res.missing
    else:
        assert res.status == "unique", (res.status, [(c.id, c.predicates) for c in res.candidates])
        assert res.best == int(want)


def test_exact_label_wins_over_a_kind_of_it(scene: SceneModel) -> None:
    idx = LabelIndex(scene)
    hit = idx.match("the chairs")
    assert hit is not None and hit[0] == {"chair"}
    no_chairs = room(objects=[o for o in scene.objects if o.label != "chair"])
    hit2 = LabelIndex(no_chairs).match("the chair")
    assert hit2 is not None and hit2[0] == {"armchair"}  # the only seat left
    assert LabelIndex(scene).tier_of("furniture") == "hypernym"


def test_distinct_classes_are_not_synonyms() -> None:
    s = room(
        objects=[
            obj(1, "stool", (1, 1, 0.3), (0.4, 0.4, 0.6)),
            obj(2, "chair", (3, 1, 0.45), (0.5, 0.5, 0.9)),
        ]
    )
    assert LabelIndex(s).match("the stool")[0] == {"stool"}  # type: ignore[index]
    assert LabelIndex(s).match("the chair")[0] == {"chair"}  # type: ignore[index]
    c = room(
        objects=[obj(1, "crate", (1, 1, 0.3), (0.4, 0.4, 0.6)), obj(2, "box", (3, 1, 0.2), (0.3, 0.3, 0.3))]
    )
    assert LabelIndex(c).match("the box")[0] == {"box"}  # type: ignore[index]


def test_candidates_carry_predicate_scores(scene: SceneModel) -> None:
    res = _resolver(scene).resolve("the black chair closest to the window")
    assert res.best == 3
    top = res.candidates[0]
    assert set(top.predicates) == {"label", "color", "near"}
    assert 0.0 < top.score <= 1.0
    assert [c.id for c in res.candidates] == [3, 2]  # the red chair is filtered out


def test_operator_position_decides_me(scene: SceneModel) -> None:
    assert _best(scene, "the chair closest to me", operator=(6.5, 1.0, 0.0)) == 3
    assert _best(scene, "the chair closest to me", operator=(1.5, 2.0, 0.0)) == 1


def test_margin_makes_a_tie_ambiguous() -> None:
    s = room(
        objects=[
            obj(1, "chair", (2.0, 3.0, 0.45), (0.5, 0.5, 0.9)),
            obj(2, "chair", (2.05, 4.0, 0.45), (0.5, 0.5, 0.9)),
            obj(9, "lamp", (2.0, 3.5, 0.8), (0.3, 0.3, 1.6)),
        ]
    )
    res = Linker(s).referring.resolve("the chair next to the lamp")
    assert res.status == "ambiguous" and sorted(res.tied) == [1, 2]


def test_router_asks_with_the_candidates_and_names_what_is_missing(scene: SceneModel) -> None:
    r = Router()
    d = r.route(RouterInput(utterance="go to the black chair"), scene=scene).decision
    assert d.kind == "clarify" and sorted(d.candidates) == [2, 3]  # type: ignore[union-attr]
    d2 = r.route(RouterInput(utterance="go to the green chair"), scene=scene).decision
    assert d2.kind == "clarify" and "green chair" in d2.question  # type: ignore[union-attr]
    d3 = r.route(RouterInput(utterance="highlight the red chair"), scene=scene).decision
    assert d3.kind == "tool_call" and d3.arguments == {"mode": "set", "object_ids": [1]}  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("spoken", "normal"),
    [("highlight the, hmm, highlight the red chair please", "highlight the red chair please"),
     ("highlight the like highlight the cup", "highlight the cup"),
     ("mark the the second chair from a left", "mark the second chair from the left"),
     ("i want two see the first chair from uh write", "i want to see the first chair from the right"),
     ("the cup nearest too you know me", "the cup nearest to me"),
     ("do you know where the chair is", "do you know where the chair is"),
     ("go go to the door", "go to the door")],
)  # fmt: skip
def test_speech_repairs_keep_the_second_saying(spoken: str, normal: str) -> None:
    from router._lexicon import normalize

    assert normalize(spoken) == normal


@pytest.mark.parametrize(
    ("phrase", "label"),
    [("the cop that is red", "cup"), ("the smallest tabel", "table"), ("the tall plan", "plant")],
)
def test_misheard_class_words(scene: SceneModel, phrase: str, label: str) -> None:
    assert _resolver(scene).parse(phrase).labels == {label}


def test_on_ranks_what_stands_on_the_base_before_what_touches_it() -> None:
    """Cup 60 stands on book 90; cup 62 on the table touches the book's corner: "the cup on the book"."""
    from scene_model import with_attributes

    objs = [
        obj(10, "table", (3.0, 5.0, 0.375), (1.2, 0.8, 0.75)),
        obj(90, "book", (3.0, 5.0, 0.77), (0.3, 0.2, 0.04)),
        obj(60, "cup", (3.0, 5.0, 0.84), (0.08, 0.08, 0.1)),
        obj(62, "cup", (3.17, 5.12, 0.8), (0.08, 0.08, 0.1)),
    ]
    sc = with_attributes(room(objects=objs))
    res = _resolver(sc).resolve("the cup on the book")
    assert res.status == "unique" and res.best == 60, [(c.id, c.predicates) for c in res.candidates]
    assert _resolver(sc).resolve("the cup on the table").status == "ambiguous"  # both, one through the book
