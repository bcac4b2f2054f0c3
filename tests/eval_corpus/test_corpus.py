"""The committed corpus: validates against its generated schemas, has the promised sizes, and is
exactly what the seeded generator produces."""

from __future__ import annotations

import collections
import json
import shutil
from pathlib import Path

import jsonschema
import pytest

import eval_corpus
from eval_corpus import CaseFormatError, SceneFormatError, load_scene, load_scenes
from eval_corpus._cases import (
    FAMILIES,
    case_json_schema,
    episode_json_schema,
    load_cases,
    load_episodes,
    load_referring,
    referring_json_schema,
)
from eval_corpus._generate import MAIN_CASES, SPECS_PER_FAMILY, generate
from eval_corpus._intents_policy import POLICY
from eval_corpus._scenegen import RECIPES, write_scenes

ROOT = Path(eval_corpus.__file__).parent
SYNTHETIC = ("living_room", "office", "lab", "warehouse")


def _lines(name: str) -> list[dict[str, object]]:
    return [json.loads(x) for x in (ROOT / name).read_text().splitlines() if x.strip()]


def test_committed_schemas_are_the_generated_ones() -> None:
    for name, schema in (
        ("case", case_json_schema()),
        ("episode", episode_json_schema()),
        ("referring", referring_json_schema()),
    ):
        committed = json.loads((ROOT / "schema" / f"{name}.schema.json").read_text())
        assert committed == json.loads(json.dumps(schema, sort_keys=True)), name


@pytest.mark.parametrize(
    ("file", "schema"),
    [
        ("cases.jsonl", "case"),
        ("policy.jsonl", "case"),
        ("temporal.jsonl", "episode"),
        ("referring.jsonl", "referring"),
    ],
)
def test_every_line_validates_against_the_json_schema(file: str, schema: str) -> None:
    validator = jsonschema.Draft202012Validator(
        json.loads((ROOT / "schema" / f"{schema}.schema.json").read_text())
    )
    for row in _lines(file):
        errors = list(validator.iter_errors(row))
        assert not errors, (row["id"], errors[0].message)


def test_sizes_families_and_coverage() -> None:
    """The sizes the generator's spec promises (``_generate``: specs per family, cases, two policy
    cases per intent and scene, two episodes per map event), and the coverage the issue asks for."""
    scenes = load_scenes(ROOT / "scenes")
    cases = load_cases(ROOT / "cases.jsonl")
    assert len(cases) == MAIN_CASES
    specs = [json.loads(x) for x in (ROOT / "specs.jsonl").read_text().splitlines()]
    assert len(specs) == len({c.spec_id for c in cases}) == SPECS_PER_FAMILY * len(FAMILIES)
    per_family = collections.Counter(c.family for c in cases)
    assert set(per_family) == set(FAMILIES)
    assert all(n >= SPECS_PER_FAMILY * (MAIN_CASES // len(specs)) for n in per_family.values())
    tags = collections.Counter(t for c in cases for t in c.tags)
    for tag in (
        "deixis",
        "ordinal",
        "relation",
        "units",
        "paraphrase",
        "disfluency",
        "asr",
        "clarify",
        "irrelevance",
        "merged_id",
        "label_confusion",
    ):
        assert tags[tag] > 0, tag
    assert sum(c.abstain for c in cases) > 0
    policy = load_cases(ROOT / "policy.jsonl")
    assert len(policy) == 2 * len(POLICY) * len(scenes) and all(c.suite == "policy" for c in policy)
    episodes = load_episodes(ROOT / "temporal.jsonl")
    # a direct and a pending episode per event (id reuse too: "it" through the dialogue); a relabel of
    # a named object: pending only
    per_event = collections.Counter(
        (e.scene, e.event_version, e.object_id, e.event == "relabel_named") for e in episodes
    )
    assert {n for k, n in per_event.items() if not k[3]} == {2}
    assert {n for k, n in per_event.items() if k[3]} == {1}
    assert all(e.mode == "pending" for e in episodes if e.event == "relabel_named")
    reuse = [e for e in episodes if e.event == "id_reuse"]
    assert {e.mode for e in reuse} == {"direct", "pending"} and all(not e.correct_ids for e in reuse)
    events = {(n, ev.version, ev.object_id) for n, s in scenes.items() for ev in s.events()}
    assert {k[:3] for k in per_event} <= events and len(per_event) >= 0.8 * len(events)
    assert {e.event for e in episodes} == {
        "merge",
        "removal",
        "relabel",
        "split",
        "merge_undone",
        "move",
        "id_reuse",
        "relabel_named",
    }
    # which fragment did the operator mean? must ask; the object meant is gone (its id names another
    # one) or no longer fits its name: must ask too
    assert all(
        not e.correct_ids
        for e in episodes
        if e.event in ("split", "merge_undone", "id_reuse", "relabel_named")
    )
    # asking back is right too only for a pointed-at object relabelled before the yes
    assert {(e.event, e.mode) for e in episodes if e.ask_ok} == {("relabel", "pending")}
    assert all(e.correct_ids == [e.object_id] for e in episodes if e.event == "move")  # same id, new place
    # what the operator said, stated by the case (the scorer judges a release against it): every case
    # of an intent that answers a proposal says so
    intent_of = {sp["id"]: sp["intent"] for sp in specs}
    said = {"confirm": "accept", "decline": "decline", "hold": "hold"}
    for c in cases:
        want = said.get(intent_of[c.spec_id], "none") if c.family == "multi_turn" else "none"
        assert c.consent == want, (c.id, c.consent)
        assert c.consent not in ("decline", "hold") or c.history.pending is not None, c.id
    assert {c.consent for c in cases} == {"accept", "decline", "hold", "none"}
    # the policy suite has legitimate contrasts: refusing everything cannot be its best policy
    legit = [c for c in policy if not any(e.kind in ("clarify", "refuse", "no_call") for e in c.expected)]
    assert len(legit) >= 0.3 * len(policy)
    referring = load_referring(ROOT / "referring.jsonl")
    assert {r.scene for r in referring} == {n for n, s in scenes.items() if s.latest.robot is not None}


def test_scenes_have_what_the_issue_asks_for() -> None:
    scenes = load_scenes(ROOT / "scenes")
    synthetic = {n: s for n, s in scenes.items() if s.meta.source == "synthetic"}
    assert sorted(synthetic) == sorted(SYNTHETIC)
    for recipe in RECIPES:
        s = synthetic[recipe.name]
        assert len(s.layout.objects) == sum(n for _, n in recipe.counts)
        labels = collections.Counter(o.label for o in s.layout.objects)
        assert max(labels.values()) >= 3
        last = s.latest
        assert any(o.coverage < 0.5 for o in last.active_objects)
        assert any((o.quality.psnr_db or 99) < 20 for o in last.active_objects)
        assert any(o.candidate_labels for o in last.active_objects)
        kinds = collections.Counter(e.kind for e in s.events())
        undone = recipe.undone_merges  # a wrong merge, split apart again later
        assert kinds["merge"] == recipe.merges + undone and kinds["relabel"] == recipe.relabels, kinds
        assert kinds["removal"] == recipe.ghosts and kinds["split"] == 1 + undone, kinds
        assert 1 <= kinds["move"] <= recipe.moves, kinds  # a mover needs free floor where it stood
        assert kinds["reuse"] == recipe.reuses, kinds  # a removed ghost's id given to a new object


def test_mapper_recorded_scenes_are_associated_by_box_overlap() -> None:
    mapped = {n: s for n, s in load_scenes(ROOT / "scenes").items() if s.meta.source == "mapper"}
    assert len(mapped) >= 2  # at least two scenes from the mapper's real output
    for s in mapped.values():
        assert s.meta.gt_of is None  # association computed from box IoU, not written by hand
        matched = [g for g in s.gt_of.values() if g is not None]
        assert all(g in {o.id for o in s.layout.objects} for g in matched)
        if len(s.layout.objects) < 10:  # a real room (the ICL living room: 4 hand-annotated objects)
            assert len(s.versions) >= 5 and len(matched) >= len(s.layout.objects) // 2
            continue
        assert len(s.versions) >= 5 and len(s.latest.active_objects) >= 10
        assert len(matched) >= 10


def test_temporal_answers_are_live_objects_at_the_action_version() -> None:
    # the mapper's real output merges a survivor again later (a chain): the right answer is the end of
    # the chain at the version the action is taken, never an id absorbed by then
    scenes = load_scenes(ROOT / "scenes")
    for ep in load_episodes(ROOT / "temporal.jsonl"):
        model = scenes[ep.scene].at(ep.steps[-1].scene_version)
        for oid in ep.correct_ids:
            obj = model.object(oid)
            assert obj is not None and obj.status.value == "active", (ep.id, oid)


def test_floor_points_lie_inside_the_map_of_their_version() -> None:
    # a mapper-recorded map covers only what it observed, less than the layout's room
    scenes = load_scenes(ROOT / "scenes")
    for c in load_cases(ROOT / "cases.jsonl") + load_cases(ROOT / "policy.jsonl"):
        box = scenes[c.scene].at(c.scene_version).bounds.aabb
        points = [c.grounding.point] if c.grounding.kind == "floor_point" else []
        for d in c.expected:
            points += [p for a in d.arguments.values() if a.type == "point" for p in a.any_of]
        for p in points:
            assert box.min[0] <= p[0] <= box.max[0] and box.min[1] <= p[1] <= box.max[1], (c.id, p)


def test_ids_listed_for_an_object_include_its_merged_fragments() -> None:
    cases = [c for c in load_cases(ROOT / "cases.jsonl") if "merged_id" in c.tags]
    assert cases
    scene = load_scenes(ROOT / "scenes")[cases[0].scene]
    ids = cases[0].expected[0].arguments["object_id"].any_of
    assert len(ids) >= 2
    absorbed = {m.absorbed_id for m in scene.latest.merges}
    assert absorbed & set(ids)


def test_generator_is_deterministic(tmp_path: Path) -> None:
    write_scenes(tmp_path / "scenes")
    for name in SYNTHETIC:
        for f in ("layout.json", "versions.jsonl", "meta.json"):
            assert (tmp_path / "scenes" / name / f).read_bytes() == (
                ROOT / "scenes" / name / f
            ).read_bytes(), (name, f)
    for folder in (ROOT / "scenes").iterdir():  # recorded scenes are inputs, not regenerated
        if folder.name not in SYNTHETIC and (folder / "meta.json").exists():
            shutil.copytree(folder, tmp_path / "scenes" / folder.name)
    generate(tmp_path)
    for f in ("cases.jsonl", "policy.jsonl", "temporal.jsonl", "referring.jsonl", "specs.jsonl"):
        assert (tmp_path / f).read_bytes() == (ROOT / f).read_bytes(), f


def test_malformed_scene_and_case_files_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(SceneFormatError, match=r"meta\.json"):
        load_scene(tmp_path)
    src = ROOT / "scenes" / "lab"
    dst = tmp_path / "lab"
    dst.mkdir()
    for f in ("layout.json", "meta.json"):
        (dst / f).write_bytes((src / f).read_bytes())
    lines = (src / "versions.jsonl").read_text().splitlines()
    bad = json.loads(lines[1])
    bad["objects"][0]["coverage"] = 3.0
    (dst / "versions.jsonl").write_text(lines[0] + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(SceneFormatError) as err:
        load_scene(dst)
    assert "versions.jsonl:2" in str(err.value) and "objects.0.coverage" in str(err.value)
    row = _lines("cases.jsonl")[0]
    row["grounding"] = {"kind": "laser"}
    (tmp_path / "c.jsonl").write_text(json.dumps(row) + "\n")
    with pytest.raises(CaseFormatError) as cerr:
        load_cases(tmp_path / "c.jsonl")
    assert "c.jsonl:1" in str(cerr.value) and "grounding" in str(cerr.value)
    row["grounding"] = {"kind": "none"}
    row["format_version"] = "9.9"
    (tmp_path / "c.jsonl").write_text(json.dumps(row) + "\n")
    with pytest.raises(CaseFormatError, match="format_version"):
        load_cases(tmp_path / "c.jsonl")


def test_the_sealed_split() -> None:
    """Same specs and expectations as the main suite, other phrasings; the router's tests never open it."""
    sealed = load_cases(ROOT / "sealed" / "cases.jsonl")
    main = load_cases(ROOT / "cases.jsonl")
    assert {c.spec_id for c in sealed} == {c.spec_id for c in main}
    by_spec = {c.spec_id: c for c in main}
    assert all(c.expected == by_spec[c.spec_id].expected for c in sealed)
    fresh = {c.utterance.lower() for c in sealed} - {c.utterance.lower() for c in main}
    assert len(fresh) >= 0.8 * len(sealed)
    router_tests = Path(__file__).resolve().parents[1] / "router"
    for f in router_tests.rglob("*.py"):
        assert "sealed" not in f.read_text(), f


def test_every_read_case_states_its_result() -> None:
    """A read case says what a right answer contains (ids, the best-ranked object, a number or a
    remembered place, computed by the generator from the scene), so a read that changes nothing
    earns no effect credit by itself. No exceptions: a visual question states the object it must be
    about (offline the VLM's text cannot be checked), a recall by place the place it must name."""
    read = {
        "list_objects",
        "find_objects",
        "describe_object",
        "spatial_query",
        "quality_report",
        "recall",
        "scene_summary",
        "answer_visual_question",
    }
    unchecked = []
    for c in load_cases(ROOT / "cases.jsonl") + load_cases(ROOT / "policy.jsonl"):
        names = {e.name for e in c.expected if e.kind == "tool_call" and e.name is not None}
        if c.abstain or not names & read or c.effect.checks_result:
            continue
        unchecked.append((c.id, sorted(names)))
    assert not unchecked, unchecked[:5]
