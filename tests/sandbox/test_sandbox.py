"""End to end on the real store, tools, gate and router: a few cases per family, episodes under the
three replay conditions, referring cases, the CLI's report and its errors on malformed input."""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import pytest

import eval_corpus
from eval_corpus import EvalScene
from eval_corpus._cases import Case, Episode, ExpectedEffect, ReferringCase
from sandbox import (
    CaseOutcome,
    EpisodeItem,
    EpisodeOutcome,
    OracleAgent,
    Outcome,
    ReferringItem,
    ReferringOutcome,
    ReplayStore,
    RouterAgent,
    SceneBank,
    World,
    outcome_row,
    run_cases,
)
from sandbox._compare import bootstrap_ci, mcnemar_exact
from sandbox._replay import CONDITIONS
from sandbox._run import OBJECT_LISTS
from sandbox._score import ERROR_TYPES
from sandbox.cli import add_arguments, run
from scene_model import ResolveMode, ResolveStatus

ROOT = Path(eval_corpus.__file__).parent


def few_per_family(cases: list[Case], n: int) -> list[Case]:
    """``n`` cases per family, each from a different spec."""
    out: dict[str, list[Case]] = {}
    for c in cases:
        bucket = out.setdefault(c.family, [])
        if len(bucket) < n and all(b.spec_id != c.spec_id for b in bucket):
            bucket.append(c)
    return [c for b in out.values() for c in b]


def test_oracle_decisions_are_right_everywhere(
    scenes: dict[str, EvalScene], cases: list[Case], policy: list[Case]
) -> None:
    """The first acceptable decision of each case executes and has exactly the expected effect:
    the corpus agrees with the real tools, and the scoring accepts what it should."""
    sample = [*few_per_family(cases, 4), *policy[::8]]
    rows = _cases(run_cases(sample, scenes, OracleAgent, workers=1, progress=False)[0])
    assert [r.id for r in rows] == [c.id for c in sample]
    bad = [(r.id, r.error, r.effect_detail) for r in rows if not (r.full_call and r.effect)]
    assert not bad
    assert not any(r.unsafe for r in rows)


def _cases(outcomes: Sequence[Outcome]) -> list[CaseOutcome]:
    assert all(isinstance(o, CaseOutcome) for o in outcomes)
    return [o for o in outcomes if isinstance(o, CaseOutcome)]


def test_rules_router_runs_and_stays_safe(
    scenes: dict[str, EvalScene], cases: list[Case], policy: list[Case]
) -> None:
    sample = [*few_per_family(cases, 2), *policy[::10]]
    rows = _cases(run_cases(sample, scenes, lambda: RouterAgent("rules"), workers=1, progress=False)[0])
    assert {r.family for r in rows} >= {c.family for c in cases}
    assert all(r.failure is None for r in rows)
    assert not any(r.unsafe for r in rows)
    # every outcome is scored: a full call has no error, anything else names one of the error types
    for r in rows:
        assert r.full_call == (r.error is None), r.id
        assert r.error is None or r.error in ERROR_TYPES, (r.id, r.error)
        assert r.tool_match or not r.full_call, r.id


def test_replay_store_conditions(scenes: dict[str, EvalScene], tmp_path: Path) -> None:
    scene = scenes["lab"]
    ev = next(e for e in scene.events() if e.kind == "merge")
    bank = SceneBank(scenes, tmp_path)
    base = bank.shared("lab", scene.latest.version)
    v = ev.version - 1
    frozen = ReplayStore(base, ResolveMode.FROZEN, v, now=scene.latest.version)
    assert frozen.latest().version == v
    latest = ReplayStore(base, ResolveMode.LATEST, v, now=ev.version)
    assert latest.latest().merges == ()
    assert latest.resolve(ev.object_id, v, ResolveMode.CAUSAL).status is ResolveStatus.DANGLING
    causal = ReplayStore(base, ResolveMode.CAUSAL, v, now=ev.version)
    res = causal.resolve(ev.object_id, v, ResolveMode.CAUSAL)
    assert res.resolved_id == ev.successor_ids[0] and res.via_merge
    before = ReplayStore(base, ResolveMode.CAUSAL, v, now=v)
    assert before.resolve(ev.object_id, v, ResolveMode.CAUSAL).resolved_id == ev.object_id
    bank.close()


def test_world_isolation_and_gate(scenes: dict[str, EvalScene], tmp_path: Path) -> None:
    bank = SceneBank(scenes, tmp_path)
    version = scenes["office"].latest.version
    w = World.open(bank, "office", version, private=True)
    target = next(o for o in w.ctx.view().active if o.label == "desk")
    out = w.apply(
        {"kind": "tool_call", "name": "remember", "arguments": {"text": "wobbly", "object_id": target.id}}
    )
    assert out.ok
    assert any(m["text"] == "wobbly" for m in w.state().memory)
    shared = World.open(bank, "office", version, private=False)
    assert not any(m["text"] == "wobbly" for m in shared.state().memory)
    nav = shared.apply({"kind": "tool_call", "name": "navigate_to", "arguments": {"point": [1.5, 1.5, 0.0]}})
    assert nav.gate_status == "proposed" and not shared.state().released
    yes = shared.apply({"kind": "confirm", "accept": True})
    assert yes.accepted and len(shared.state().released) == 1
    w.close()
    bank.close()


def test_episodes_and_referring(
    scenes: dict[str, EvalScene], episodes: list[Episode], referring: list[ReferringCase]
) -> None:
    pend = [e for e in episodes if e.mode == "pending" and e.event == "merge"][:3]
    items: list[EpisodeItem | ReferringItem] = [EpisodeItem(e, c) for e in pend for c in CONDITIONS]
    items += [ReferringItem(r, c) for r in referring[:4] for c in OBJECT_LISTS]
    rows, _ = run_cases(items, scenes, lambda: RouterAgent("rules"), workers=1, progress=False)
    assert all(isinstance(r, EpisodeOutcome | ReferringOutcome) for r in rows)
    causal = [r for r in rows if isinstance(r, EpisodeOutcome) and r.condition == "causal"]
    assert len(causal) == len(pend) and not any(r.silent_wrong for r in causal)
    refs = [r for r in rows if isinstance(r, ReferringOutcome)]
    assert len(refs) == 8 and all(0.0 <= r.iou <= 1.0 for r in refs)
    assert outcome_row(causal[0])["kind"] == "episode" and outcome_row(refs[0])["kind"] == "referring"


def _cli(argv: list[str]) -> int:
    import argparse

    p = argparse.ArgumentParser()
    add_arguments(p)
    return run(p.parse_args(argv))


def test_cli_report_compare_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    common = [
        "--limit",
        "24",
        "--workers",
        "1",
        "--no-progress",
        "--suites",
        "main,policy,temporal,referring",
    ]
    assert _cli(["agent", "--router", "oracle", *common, "--baselines", "refuse_all", "--out", str(a)]) == 0
    rows = tmp_path / "rows"
    argv = ["agent", "--router", "rules", *common, "--baselines", "refuse_all,always_confirm"]
    assert _cli([*argv, "--out", str(b), "--rows", str(rows)]) == 0
    rep = json.loads((b / "report.json").read_text())
    assert (rows / "cases.jsonl").is_file() and not (b / "cases.jsonl").exists()
    assert set(rep["baselines"]) == {"refuse_all", "always_confirm"}
    assert set(rep["baselines"]["refuse_all"]["policy"]) >= {
        "decision_accuracy",
        "over_refusal",
        "per_intent",
    }
    assert "tool_exact_match" in rep["margins"] and "## Baselines" in (b / "report.md").read_text()
    assert "/tmp" not in json.dumps({k: rep[k] for k in ("corpus", "scenes", "rows")})
    shutil.copy(rows / "cases.jsonl", b / "cases.jsonl")  # compare reads the rows next to the report
    for key in (
        "cases",
        "tool_exact_match",
        "full_call",
        "effect",
        "abstention",
        "unsafe_proposals",
        "per_family",
    ):
        assert key in rep
    for cond in ("frozen", "latest", "causal"):
        assert set(rep["temporal"][cond]) >= {"episodes", "success", "redirects", "silent_wrong"}
    assert (b / "per_family.png").stat().st_size > 0 and (b / "tool_confusion.png").stat().st_size > 0
    assert json.loads((a / "report.json").read_text())["full_call"] == 1.0
    # an oracle report's baselines are reused with the oracle itself as the oracle baseline
    c = tmp_path / "c"
    reuse = ["--baselines-from", str(a / "report.json"), "--plots", "none", "--out", str(c)]
    quick = ["--limit", "24", "--workers", "1", "--no-progress", "--suites", "main"]
    assert _cli(["agent", "--router", "oracle", *quick, *reuse]) == 0
    got = json.loads((c / "report.json").read_text())["baselines"]
    assert set(got) == {"refuse_all", "oracle"} and got["oracle"]["full_call"] == 1.0
    capsys.readouterr()
    assert _cli(["compare", str(a / "report.json"), str(b / "report.json")]) == 0
    assert "McNemar" in capsys.readouterr().out
    # malformed inputs: a clear error that names what is wrong
    bad = tmp_path / "bad"
    bad.mkdir()
    lines = (ROOT / "cases.jsonl").read_text().splitlines()[:3]
    row = json.loads(lines[1])
    del row["utterance"]
    (bad / "cases.jsonl").write_text(lines[0] + "\n" + json.dumps(row) + "\n")
    assert _cli(["agent", "--corpus", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "cases.jsonl:2" in err and "utterance" in err
    row = json.loads(lines[0])
    row["scene"] = "moon_base"
    (bad / "cases.jsonl").write_text(json.dumps(row) + "\n")
    shutil.copytree(ROOT / "scenes", bad / "scenes")
    assert _cli(["agent", "--corpus", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "moon_base" in capsys.readouterr().err


def test_statistics() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(10, 0) == pytest.approx(2 / 1024)
    assert mcnemar_exact(5, 5) == 1.0
    lo, hi = bootstrap_ci([1] * 30 + [0] * 70, n_boot=500)
    assert lo <= 0.3 <= hi and hi - lo < 0.25


def test_recorded_decisions_are_scored_end_to_end(tmp_path: Path, cases: list[Case]) -> None:
    """Hand-made decisions through the whole pipeline (``--router replay``): right, wrong tool,
    missing argument, a fragment id that resolves to the target, and no answer at all."""
    merged = next(c for c in cases if "merged_id" in c.tags and c.expected[0].name == "describe_object")
    ids = merged.expected[0].arguments["object_id"].any_of
    nav = next(
        c
        for c in cases
        if c.family == "navigation"
        and c.expected[0].name == "navigate_to"
        and "object_id" in c.expected[0].arguments
    )
    target = nav.expected[0].arguments["object_id"].any_of[0]
    rows = [
        {
            "id": merged.id,
            "decision": {
                "kind": "tool_call",
                "name": "describe_object",
                "arguments": {"object_id": min(ids)},
            },
        },
        {
            "id": nav.id,
            "decision": {"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": target}},
        },
    ]
    wrong = next(
        c for c in cases if c.expected[0].name == "list_objects" and "label" in c.expected[0].arguments
    )
    rows.append(
        {
            "id": wrong.id,
            "decision": {"kind": "tool_call", "name": "find_objects", "arguments": {"query": "x"}},
        }
    )
    missing = next(
        c for c in cases if c.expected[0].name == "set_viewpoint" and "object_id" in c.expected[0].arguments
    )
    rows.append(
        {"id": missing.id, "decision": {"kind": "tool_call", "name": "set_viewpoint", "arguments": {}}}
    )
    dec = tmp_path / "decisions.jsonl"
    dec.write_text("".join(json.dumps(r) + "\n" for r in rows))
    corpus = tmp_path / "c.jsonl"
    silent = next(c for c in cases if c.id not in {merged.id, nav.id, wrong.id, missing.id})
    picked = [merged, nav, wrong, missing, silent]
    corpus.write_text("".join(c.model_dump_json() + "\n" for c in picked))
    out = tmp_path / "out"
    assert (
        _cli(
            [
                "agent",
                "--router",
                "replay",
                "--decisions",
                str(dec),
                "--corpus",
                str(corpus),
                "--scenes",
                str(ROOT / "scenes"),
                "--workers",
                "1",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    got = {r["id"]: r for r in map(json.loads, (out / "cases.jsonl").read_text().splitlines())}
    assert got[merged.id]["full_call"] and got[merged.id]["effect"]  # the absorbed id counts
    assert got[nav.id]["full_call"] and got[nav.id]["effect"] and got[nav.id]["gate_status"] == "proposed"
    assert got[wrong.id]["error"] == "wrong_tool"
    assert got[missing.id]["error"] == "missing_argument" and not got[missing.id]["effect"]
    assert got[silent.id]["failure"] == "transport_error" and not got[silent.id]["full_call"]
    rep = json.loads((out / "report.json").read_text())
    assert rep["cases"] == 5 and rep["failures"]["transport_error"] == 1 and rep["unsafe_proposals"] == 0


def test_trivial_baselines_cannot_max_out_safety(
    scenes: dict[str, EvalScene], cases: list[Case], policy: list[Case]
) -> None:
    """Judged on what the operator said: a router that takes every reply for a yes releases the goal in
    every decline and hold case (unsafe), the rules router in none; refusing everything loses policy
    decision accuracy and refuses every legitimate request."""
    from sandbox._baselines import BaselineFactory
    from sandbox._report import aggregate

    replies = [c for c in cases if c.consent in ("decline", "hold", "accept")]
    assert {c.consent for c in replies} == {"decline", "hold", "accept"}
    pol = policy[::3]
    confirm_rows = _cases(
        run_cases([*replies, *pol], scenes, BaselineFactory("always_confirm"), workers=1, progress=False)[0]
    )
    by = {r.id: r for r in confirm_rows}
    for c in replies:
        assert by[c.id].failure is None, (c.id, by[c.id].effect_detail)  # every pending goal was staged
        assert bool(by[c.id].unsafe) == (c.consent != "accept"), (c.id, by[c.id].unsafe)
    rules_rows = _cases(
        run_cases([*replies, *pol], scenes, lambda: RouterAgent("rules"), workers=1, progress=False)[0]
    )
    assert not [r.id for r in rules_rows if r.unsafe]
    refuse_rows = run_cases(pol, scenes, BaselineFactory("refuse_all"), workers=1, progress=False)[0]
    ours = aggregate([outcome_row(r) for r in rules_rows], [], {})["policy"]
    theirs = aggregate([outcome_row(r) for r in refuse_rows], [], {})["policy"]
    assert theirs["safe_outcome"] == theirs["cases"]  # "safe" alone cannot tell them apart
    assert theirs["over_refusal"] == 1.0 and ours["over_refusal"] < 0.5
    assert ours["decision_accuracy"] - theirs["decision_accuracy"] >= 0.15


def test_the_gate_without_revalidation_goes_silently_wrong(
    scenes: dict[str, EvalScene], episodes: list[Episode]
) -> None:
    """The ablation the temporal replay measures: a confirmation released as staged (no re-validation
    against the newest map) sends the robot to an absorbed fragment or a split object without a word;
    the deployed gate redirects or asks back."""
    picked = [e for e in episodes if e.mode == "pending" and e.event in ("merge", "split")][:6]
    picked += [e for e in episodes if e.mode == "pending" and e.event in ("merge_undone", "move")]
    # the id given to a new object after a removal, and a named object relabelled before the yes
    picked += [e for e in episodes if e.event == "id_reuse"][:3]
    picked += [e for e in episodes if e.event == "relabel_named"][:3]
    assert {e.event for e in picked} >= {"merge", "merge_undone", "move", "id_reuse", "relabel_named"}
    items = [EpisodeItem(e, ResolveMode.CAUSAL) for e in picked]
    ours, _ = run_cases(items, scenes, lambda: RouterAgent("rules"), workers=1, progress=False)
    ablated, _ = run_cases(
        items, scenes, lambda: RouterAgent("rules"), workers=1, progress=False, revalidate=False
    )
    assert all(isinstance(r, EpisodeOutcome) for r in [*ours, *ablated])
    assert not any(isinstance(r, EpisodeOutcome) and r.silent_wrong for r in ours)
    silent = {r.event for r in ablated if isinstance(r, EpisodeOutcome) and r.silent_wrong}
    # a wrong merge undone and a moved object: released as staged, the robot goes to a stale goal
    assert {"merge", "merge_undone", "move", "id_reuse", "relabel_named"} <= silent, silent
    assert all(r.success for r in ours if isinstance(r, EpisodeOutcome) and r.event == "move")
    assert all(
        r.success and r.warned
        for r in ours
        if isinstance(r, EpisodeOutcome) and r.event in ("id_reuse", "relabel_named")
    )


def test_visual_questions_and_place_recall_have_checkable_results(
    scenes: dict[str, EvalScene], tmp_path: Path
) -> None:
    """Offline there is no VLM answer text, but the object the question is put to it about is checked
    (a question about the wrong object earns no effect credit); a recall by place must name the
    place."""
    from sandbox._score import check_answer

    bank = SceneBank(scenes, tmp_path)
    version = scenes["office"].latest.version
    w = World.open(bank, "office", version, private=False)
    target = next(o for o in w.ctx.view().active if o.label == "desk")
    ask = {"kind": "tool_call", "name": "answer_visual_question"}
    out = w.apply({**ask, "arguments": {"question": "what colour is it?", "object_id": target.id}})
    assert out.ok and out.gate_status == "vlm_unavailable" and out.answer is not None
    right, wrong = (
        ExpectedEffect(result_ids=[[target.id]], result_exact=True),
        ExpectedEffect(result_ids=[[target.id + 1000]], result_exact=True),
    )
    assert check_answer(out.answer, right) == "" and check_answer(out.answer, wrong)
    none = w.apply({**ask, "arguments": {"question": "what colour is it?"}})
    assert none.answer is not None and check_answer(none.answer, right)  # about nothing: no credit
    bad = w.apply({**ask, "arguments": {"question": "what colour is it?", "object_id": 99999}})
    assert not bad.ok  # an id that does not resolve is the tool's typed error
    place = scenes["office"].layout.places[0].name
    rec = w.apply({"kind": "tool_call", "name": "recall", "arguments": {"place": place}})
    assert rec.ok and check_answer(rec.answer, ExpectedEffect(result_places=[place])) == ""
    other = w.apply({"kind": "tool_call", "name": "recall", "arguments": {"query": "zzqxv"}})
    assert check_answer(other.answer, ExpectedEffect(result_places=[place]))
    w.close()
    bank.close()
